# The documentation site: `mkdocs serve` to read it, `mkdocs build --strict` (run by
# tests/test_docs.py) to check it. Offline: no fonts or scripts from elsewhere (with
# UAVPATH_REPO_URL set, the theme's header link to the repository asks its host for its stars).
site_name: uavpath
site_description: Deep-RL UAV path planning in 3-D worlds with moving obstacles, in JAX.
docs_dir: docs
site_dir: site
strict: true
# The repository's web view, for each page's edit link and for the links to files outside docs/
# (the code, research/, benchmarks/, tests/: docs/hooks/repo_links.py rewrites them). The project
# has no public address yet, so it is read from the environment, e.g.
#   UAVPATH_REPO_URL=https://github.com/OWNER/uavpath mkdocs build
# Unset, the site carries copies of the linked files instead (under repository/), and has no
# edit links. edit_uri also gives the branch the file links point to (blob/main/...).
repo_url: !ENV [UAVPATH_REPO_URL, null]
edit_uri: edit/main/docs/
hooks:
  - docs/hooks/repo_links.py
exclude_docs: |
  /hooks/

theme:
  name: material
  font: false
  features:
    - content.code.copy
    - content.action.edit    # with repo_url (UAVPATH_REPO_URL) only
    - navigation.sections

nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - The environment: environment.md
  - Training: training.md
  - Settings reference: settings.md
  - Evaluation and export: evaluation.md
  - Baselines: results/baselines.md
  - Reproducing the paper: reproduce.md
  - Benchmarks and reports: benchmark.md
  - Architecture: architecture.md
  - Add a learner: add-a-learner.md
  - API reference: api.md

markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 2

validation:
  links:
    # Links to the repository beside docs/ are rewritten by the hook above, so any link mkdocs
    # cannot resolve is dead: a warning, which --strict makes an error. tests/test_docs.py also
    # checks that every relative link resolves to a tracked file, and that no link of the built
    # site (both ways, with and without repo_url) is dead.
    not_found: warn
    unrecognized_links: warn
    anchors: warn
