"""What the grader does to its own host: atomic writes of its outputs and its own memory bound.

The bottom of the grader's layering: the command line, the orchestration
(:mod:`.runner`), the gradebook and the Gradescope entry point import this
module; it imports none of them.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["write_atomic", "bound_memory", "GRADER_MEMORY_BYTES"]

#: The grader's own address-space bound (it parses notebooks, builds hidden cases, judges).
GRADER_MEMORY_BYTES = 8 * 1024 ** 3


def bound_memory(limit: int = GRADER_MEMORY_BYTES) -> None:
    """Cap this process's address space at ``limit`` bytes (never raising a lower existing cap)."""
    import resource

    if limit <= 0:
        raise ValueError(f"limit must be positive, got {limit!r}")
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    want = limit if hard == resource.RLIM_INFINITY else min(limit, hard)
    if soft == resource.RLIM_INFINITY or soft > want:
        resource.setrlimit(resource.RLIMIT_AS, (want, hard))


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that readers never see half a file and nothing else
    can be hit: a fresh temporary file with an unpredictable name (``O_EXCL``, never
    through a symlink) in ``path``'s directory, then a rename onto ``path``, which
    replaces a symlink there rather than writing through it. Refuses a directory any
    other user can write to, and a ``path`` that is a directory.
    """
    import stat

    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    dfd = os.open(parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        st = os.fstat(dfd)
        if st.st_mode & stat.S_IWOTH or (st.st_uid != os.geteuid() and st.st_mode & stat.S_IWGRP):
            raise PermissionError(f"refusing to write {path}: other users can write to {parent} "
                                  "(choose a directory only you can write to)")
        try:
            cur = os.stat(path.name, dir_fd=dfd, follow_symlinks=False)
            if stat.S_ISDIR(cur.st_mode):
                raise IsADirectoryError(f"refusing to write {path}: it is a directory")
        except FileNotFoundError:
            pass
        import secrets

        data = text.encode("utf-8")
        for _ in range(100):
            tmp = f".{path.name}.{secrets.token_hex(8)}.tmp"
            try:
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644,
                             dir_fd=dfd)
                break
            except FileExistsError:
                continue
        else:  # pragma: no cover
            raise FileExistsError(f"could not create a temporary file in {parent}")
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        try:
            os.replace(tmp, path.name, src_dir_fd=dfd, dst_dir_fd=dfd)
        except BaseException:
            os.unlink(tmp, dir_fd=dfd)
            raise
    finally:
        os.close(dfd)
