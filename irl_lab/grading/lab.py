"""The course's JupyterLab: ``make lab`` and the zip's ``install.py --lab`` start it with
:data:`SERVER_ARGS`, which enable this server extension and its pre-save hook:

* **Serves the built book** at ``/irl-lab-book/`` (:data:`~irl_lab.grading.assign.BOOK_ROUTE`),
  from ``--IrlLab.book_dir`` (``book/_build/html`` in the repository, ``book/`` in the course
  zip). Without a published address (``html.baseurl``) the notebooks' chapter links are
  ``/irl-lab-book/NN_name.html#anchor``: JupyterLab opens such a server-absolute link in a new
  tab, on this server, so they work wherever the notebook is opened in the course's JupyterLab.
* **Keeps the course notebooks clean on save.** Opening a notebook makes the kernel fill in its
  ``language_info`` (version, mimetype, ...) and the kernel's display name, and JupyterLab
  autosaves that. The pre-save hook :func:`clean_notebook_metadata` puts back the metadata
  ``assign`` writes, so a notebook that was opened (and not edited) keeps its bytes and
  ``assign --check`` stays clean. It is set as ``ContentsManager.pre_save_hook`` (config, not
  registered by the extension) because another extension (jupytext's) may replace the
  contents manager after this one has loaded; a new manager reads the same config.
"""
from __future__ import annotations

import copy
import os
from pathlib import Path
from typing import Any

from traitlets import Unicode
from traitlets.config import Configurable

from .assign import BOOK_ROUTE, KERNELSPEC, LANGUAGE_INFO

__all__ = ["IrlLab", "clean_notebook_metadata", "EXTENSION", "SERVER_ARGS"]

#: The module name to enable in ``ServerApp.jpserver_extensions``.
EXTENSION = __name__
#: The options that make a ``jupyter lab`` the course's (plus ``--IrlLab.book_dir=...``);
#: spelt out again in the Makefile and the zip's install.py (standard library only), and
#: tests/test_lab.py checks that the three agree.
SERVER_ARGS = (f"--ServerApp.jpserver_extensions={EXTENSION}=True",
               f"--ContentsManager.pre_save_hook={EXTENSION}.clean_notebook_metadata")


class IrlLab(Configurable):
    """Settings of the extension (``--IrlLab.book_dir=...`` on the command line)."""

    book_dir = Unicode("", config=True,
                       help="The built book's HTML folder, served at /irl-lab-book/ (empty: not served).")


def clean_notebook_metadata(model: dict, **_: Any) -> None:
    """Pre-save hook: give a course notebook (``metadata.irl_lab`` set) back the kernel
    metadata ``assign`` writes. Other files and notebooks are left as they are.

    Parameters
    ----------
    model : dict
        The contents model being saved (``type``, ``content``); changed in place.
    """
    if model.get("type") != "notebook" or not isinstance(model.get("content"), dict):
        return
    meta = model["content"].get("metadata")
    if not isinstance(meta, dict) or "irl_lab" not in meta:
        return
    meta["kernelspec"] = copy.deepcopy(KERNELSPEC)
    meta["language_info"] = copy.deepcopy(LANGUAGE_INFO)


def _jupyter_server_extension_points() -> list:
    return [{"module": EXTENSION}]


def _load_jupyter_server_extension(serverapp) -> None:
    from jupyter_server.base.handlers import JupyterHandler
    from jupyter_server.utils import url_path_join
    from tornado import web

    settings = IrlLab(config=serverapp.config)

    book = Path(settings.book_dir).expanduser().resolve() if settings.book_dir else None
    if book is not None and not (book / "index.html").is_file():
        serverapp.log.warning("irl-lab: no built book in %s (run `make book`): chapter links answer 404", book)

    class BookHandler(JupyterHandler, web.StaticFileHandler):
        """The built book, to a logged-in user, as a normal page (scripts and MathJax run)."""

        auth_resource = "contents"

        @web.authenticated
        def get(self, path: str, include_body: bool = True):
            if book is None or not book.is_dir():
                raise web.HTTPError(404, "the book is not built here: run `make book`")
            return web.StaticFileHandler.get(self, path, include_body=include_body)

        @web.authenticated
        def head(self, path: str):
            return self.get(path, include_body=False)

    route = url_path_join(serverapp.base_url, BOOK_ROUTE, "(.*)")
    serverapp.web_app.add_handlers(".*$", [(route, BookHandler,
                                            {"path": str(book or os.devnull), "default_filename": "index.html"})])
    serverapp.log.info("irl-lab: the book %s at %s", book, url_path_join(serverapp.base_url, BOOK_ROUTE))


# Older servers (notebook 6 / jupyter_server 1) look for the unprefixed name.
load_jupyter_server_extension = _load_jupyter_server_extension
