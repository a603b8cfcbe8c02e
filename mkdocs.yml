site_name: CartDock
site_description: A Gymnasium environment and evaluation suite for docking under passive carts from 2D LiDAR scans
docs_dir: docs
strict: true
exclude_docs: |
  examples/*.py
  hooks.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    scheme: default

hooks:
  - docs/hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_submodules: true
            members_order: source
            heading_level: 2

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The environment: environment.md
  - Localizers: localizers.md
  - Belief filters: filters.md
  - Graceful controller: graceful.md
  - Studies:
      - Paper: studies/paper.md
      - Filters: studies/filters.md
      - Realism: studies/realism.md
      - Sensitivity: studies/sensitivity.md
      - Sweep and envelope: studies/sweep.md
      - Robustness: studies/robustness.md
      - Learned: studies/learned.md
      - Certification: studies/certify.md
      - Docking with retries: studies/docking.md
  - Training: training.md
  - ROS bags: ros.md
  - Live ROS 2: live-ros2.md
  - Ray: ray.md
  - Benchmarks: benchmarks.md
  - Extending: extending.md
  - API reference:
      - dock_env: reference/dock_env.md
      - localizers: reference/localizers.md
      - controllers: reference/controllers.md
      - experiments: reference/experiments.md
