# Jupyter Book 1.x configuration for the irl-lab textbook.
# Build with `make book` (runs `jupyter-book build book -W -n --keep-going`).
# Everything here is chosen so that the book builds and reads fully offline.

title: "Inverse Reinforcement Learning"
author: "the irl-lab authors"
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns: [_build, Thumbs.db, .DS_Store, "**.ipynb_checkpoints", README.md]

# Every chapter is a MyST Markdown notebook, executed on every build. A cell
# error fails the build (raise_on_error), and so does any Sphinx warning (-W).
execute:
  execute_notebooks: force
  timeout: 120            # seconds per cell; the whole book must build in < 3 min
  allow_errors: false
  raise_on_error: true
  run_in_temp: false
  stderr_output: show

parse:
  myst_enable_extensions:
    - amsmath
    - colon_fence
    - deflist
    - dollarmath
    - html_image
    - substitution
    - tasklist
    - attrs_inline
  myst_url_schemes: [mailto, http, https]
  myst_dmath_double_inline: true

bibtex_bibfiles:
  - references.bib

html:
  favicon: "_static/favicon.svg"
  use_edit_page_button: false
  use_repository_button: false
  use_issues_button: false
  use_multitoc_numbering: true
  home_page_in_navbar: false   # the book title at the top of the sidebar links home
  extra_footer: ""
  announcement: ""
  baseurl: ""
  analytics:
    google_analytics_id: ""
    plausible_analytics_domain: ""
  comments:
    hypothesis: false
    utterances: false

# No launch buttons, no Thebe, no Binder/Colab: nothing may reach the network.
launch_buttons:
  notebook_interface: classic
  binderhub_url: ""
  jupyterhub_url: ""
  thebe: false
  colab_url: ""
  deepnote_url: ""

repository:
  url: ""
  path_to_book: book
  branch: main

latex:
  latex_documents:
    targetname: irl-lab.tex

sphinx:
  # NOTE: `config.extensions` below replaces Jupyter Book's default extension
  # list (it is the only way to drop sphinx_thebe, whose script hard-codes a
  # CDN URL). Add new extensions THERE; `extra_extensions` is overridden.
  extra_extensions:
    - sphinx-mathjax-offline
  config:
    extensions:
      - sphinx_togglebutton
      - sphinx_copybutton
      - myst_nb
      - jupyter_book
      - sphinx_comments
      - sphinx_external_toc
      - sphinx_design
      - sphinx_book_theme
      - sphinxcontrib.bibtex
      # Check-your-understanding exercises with folded solutions, and theorems
      # with proofs (both pinned in environment.txt).
      - sphinx_exercise
      - sphinx_proof
      # Copies MathJax 3 into _build/html/_static/mathjax; the module name has hyphens.
      - sphinx-mathjax-offline
    # Served locally by sphinx-mathjax-offline (the module name has hyphens).
    mathjax_path: mathjax/tex-chtml.js
    html_theme_options:
      use_download_button: true
      use_fullscreen_button: true
      use_repository_button: false
      use_edit_page_button: false
      use_issues_button: false
      use_source_button: false
      show_toc_level: 2
      # pydata-sphinx-theme 0.17 would otherwise add a header bar holding a
      # second search box above the book (sphinx-book-theme already has one).
      navbar_persistent: []
      home_page_in_toc: false
      launch_buttons: {}
      navigation_with_keys: false
      analytics: {}
    html_context:
      # Light by default (figures are drawn on white). Without a value the
      # theme logs a console error ("Got invalid theme mode").
      default_mode: light
    html_show_sourcelink: false
    html_last_updated_fmt: ""
    myst_dmath_double_inline: true
    myst_heading_anchors: 3
    # Undefined TeX macros become MathJax errors (caught by the browser check)
    # instead of silently rendering as red text.
    mathjax3_config:
      tex:
        packages: {"[-]": [noundefined]}
    # myst-nb would add require.js and the ipywidgets manager from CDNs.
    nb_ipywidgets_js: {}
    numfig: true
    math_numfig: true
    numfig_secnum_depth: 1
    math_eqref_format: "({number})"
    # Numeric labels in text ("Abbeel and Ng [1]") match the numbered bibliography.
    bibtex_reference_style: label
    bibtex_default_style: plain
    suppress_warnings: []
