# The documentation site: `make docs` builds it into build/site with --strict (a warning fails).
# tests/test_readme.py reads README.md and then these pages in this order, as one story: every
# command runs as written, on bundled files or on files an earlier command wrote.
site_name: ident
site_description: System identification of robot dynamics
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
# The home page is the repository's README (docs/index.md says so), its links made relative to docs/.
hooks:
  - docs/_hooks/readme.py
exclude_docs: |
  /_hooks/
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Commands:
      - ident model: commands/model.md
      - ident design: commands/design.md
      - ident simulate: commands/simulate.md
      - ident fit: commands/fit.md
      - ident report: commands/report.md
      - ident validate: commands/validate.md
      - ident export: commands/export.md
      - ident torque: commands/torque.md
      - ident size: commands/size.md
      - ident frame: commands/frame.md
      - ident fleet: commands/fleet.md
  - Real data (Panda): real-data.md
  - Concepts:
      - Base parameters: concepts/base-parameters.md
      - Signal processing: concepts/signal-processing.md
      - σ and its calibration: concepts/uncertainty.md
      - Physically consistent fits: concepts/physical.md
      - Friction models: concepts/friction.md
      - Closed-loop logs: concepts/closed-loop.md
      - Closed chains: concepts/closed-chains.md
      - Limits: concepts/limits.md
  - Files:
      - Model files: files/model-yaml.md
      - Logs (MCAP, CSV): files/logs.md
      - fit.json: files/fit-json.md
      - design.json: files/design-json.md
      - Controller files: files/controller.md
      - Limit, obstacle and view files: files/obstacles-and-views.md
      - Fleet manifests: files/fleet-manifest.md
  - Benchmarks: benchmarks.md
  - Python API: python.md
  - Architecture: architecture.md
  - How it is tested: testing.md
  - References: references.md
  - Changelog: changelog.md
