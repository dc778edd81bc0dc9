site_name: rled
site_description: Motion control of robot manipulators driven by electric motors (CasADi + Pinocchio)
repo_name: rled
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - docs/hooks.py
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocs-jupyter:
      execute: false
      include: ["notebooks/*.ipynb"]
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # rled maps its folders under one package (pyproject's package-dir), which static analysis
          # cannot follow from the checkout: docs/hooks.py lays the package out here as links first.
          paths: [.cache/package-view]
          options:
            show_submodules: true
            docstring_style: sphinx
            show_source: false
            members_order: source
            filters: ["!^_"]
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - User guide: guide.md
  - Commands:
      - rled robots: commands/robots.md
      - rled reproduce: commands/reproduce.md
      - rled simulate: commands/simulate.md
      - rled codegen: commands/codegen.md
      - rled fmu: commands/fmu.md
      - rled verify: commands/verify.md
      - rled pil: commands/pil.md
      - rled sweep: commands/sweep.md
      - rled tune: commands/tune.md
  - Sweep spec format: sweep-spec.md
  - Tuning spec format: tune-spec.md
  - What the toolkit finds about the paper: paper.md
  - Benchmarks: benchmarks.md
  - Notebooks:
      - Reproduction: notebooks/reproduction.ipynb
      - Verification: notebooks/verification.ipynb
      - Sweep: notebooks/sweep.ipynb
      - Tuning: notebooks/tuning.ipynb
  - API reference:
      - robot_models: api/robot_models.md
      - controllers: api/controllers.md
      - codegen: api/codegen.md
      - studies: api/studies.md
