# The docs site: `make docs` builds it into site/ with --strict (any warning
# fails: a broken link, a missing page or anchor, an API reference that does
# not resolve). The reference pages are generated from the code at build time
# by docs/gen_reference.py.
site_name: runcurve
site_description: Energy-optimal run curves of several trains on a DC feeding circuit (Ko & Miyatake 2006)
docs_dir: docs
site_dir: site
exclude_docs: |
  gen_reference.py
  __pycache__/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

hooks:
  - docs/gen_reference.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            members_order: source
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            heading_level: 2
            filters: ["!^_"]
            show_if_no_docstring: true

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Tutorials:
      - Reproduce the paper: paper_reproduction.md
      - Your own line: tutorials/own_line.md
      - A sweep and its analysis: tutorials/sweep.md
  - How-to:
      - Run on a Dask cluster: howto/dask.md
      - Resume after a crash: howto/resume.md
      - Calibrate: howto/calibrate.md
      - Add a characteristic or a method: howto/extend.md
  - Reference:
      - Writing a study: studies.md
      - Study keys: reference/study_keys.md
      - Command line: reference/cli.md
      - Result tables: reference/tables.md
      - API:
          - Code layout: reference/api/index.md
          - Kernels: reference/api/kernels.md
          - Schema and study: reference/api/study.md
          - Importers: reference/api/importers.md
          - Model: reference/api/model.md
          - Optimisation: reference/api/optimize.md
          - Running: reference/api/run.md
          - Output: reference/api/output.md
          - Tools: reference/api/tools.md
  - Explanation:
      - The model: model.md
      - Validation: explanation/validation.md
      - Performance: explanation/performance.md
      - Where the optimiser's time goes: optimiser_speed.md
      - Design decisions: decisions.md
