# The documentation site: `make docs` builds it into site/ with `mkdocs build --strict`
# (a broken link, a missing reference or a warning is an error). Offline: no CDN fonts or
# scripts (theme.font: false; the offline plugin bundles the search index, so search works
# from the built files, over http and from file://).
site_name: opsrl
site_description: Spacecraft operations procedures from shielded deep reinforcement learning
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
exclude_docs: |
  hooks.py
hooks:
  - docs/hooks.py
theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - search.highlight
    - content.code.copy
    - search.share
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_submodules: true
            members_order: source
            filters: ["!^_"]
            show_root_heading: true
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true
extra_javascript:
  - js/render-check.js
markdown_extensions:
  - admonition
  - pymdownx.details
  - pymdownx.superfences
  - tables
  - toc:
      permalink: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Train and evaluate on stationkeeping: tutorials/stationkeeping.md
      - LEO on the surrogate and on Basilisk: tutorials/leo.md
      - Shields: tutorials/shields.md
      - Procedures: tutorials/procedures.md
      - Studies: tutorials/studies.md
      - Add your own task: tutorials/add-your-own-task.md
  - Concepts:
      - Overview: concepts/index.md
      - Mars stationkeeping: concepts/stationkeeping.md
      - LEO attitude and health: concepts/leo.md
  - Reference:
      - Command line: reference/cli.md
      - File formats: reference/formats.md
      - Layout: reference/layout.md
      - API:
          - Top-level modules: reference/api/core.md
          - opsrl.tasks: reference/api/tasks.md
          - opsrl.envs: reference/api/envs.md
          - opsrl.shields: reference/api/shields.md
          - opsrl.agents: reference/api/agents.md
          - opsrl.studies: reference/api/studies.md
          - opsrl.procedures: reference/api/procedures.md
          - opsrl.results: reference/api/results.md
  - Results:
      - Paper Table 4: results/table4.md
      - Studies: results/studies.md
  - Benchmarks: benchmarks.md
  - Development: development.md
  - Release notes: release-notes.md
