# The documentation site: `mkdocs serve` to read it, `mkdocs build --strict` (run by
# tests/test_docs.py) to check it. Offline: no fonts or scripts from elsewhere.
site_name: uavpath
site_description: Deep-RL UAV path planning in 3-D worlds with moving obstacles, in JAX.
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false
  features:
    - content.code.copy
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
    # The pages link to the code, the benchmark files and the research record, which live in
    # the repository beside docs/ (readable on GitHub, not part of the site); tests/test_docs.py
    # checks that every such link resolves to a tracked file.
    not_found: info
    anchors: warn
