site_name: quadimpact
site_description: >-
  Sensor-free foot impact estimation (ANN + UKF on motor currents) and terrain-adaptive
  locomotion learning for a 2-DoF-leg quadruped in PyBullet
docs_dir: docs
strict: true

theme:
  name: material
  font: false  # the system's fonts: the site loads nothing from elsewhere
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      primary: indigo
      toggle: {icon: material/brightness-4, name: Light mode}

hooks:
  - docs/hooks/env_pages.py
  - docs/hooks/results_files.py
  - docs/hooks/api_pages.py

exclude_docs: |
  hooks/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - md_in_html
  - footnotes
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]  # the repository root (the hook makes it absolute)
      check_paths: true  # a missing include fails the build

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false  # the signatures carry the types
            docstring_section_style: list
            heading_level: 2
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            separate_signature: true
            show_signature_annotations: true
            merge_init_into_class: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Robot and motor: robot.md
  - Sensors: sensors.md
  - Estimator:
      - The estimator: estimator.md
      - Results against PyBullet: estimator-results.md
      - Contact estimators: estimators.md
      - Real-robot logs: real-robot.md
  - Environments:
      - envs/index.md
      - QuadImpact-v0: envs/quadimpact.md
      - QuadImpactEvents-v0: envs/quadimpact-events.md
  - Training: training.md
  - Studies:
      - studies/index.md
      - The arms study: studies/arms.md
      - The blind baseline: studies/blind-baseline.md
      - The scripted controller: studies/scripted.md
      - The terrain ladder: studies/ladder.md
      - Algorithm pilots: studies/pilots.md
      - The leveling pilot: studies/leveling.md
      - Shipping a policy: studies/shipping.md
  - Benchmarks: benchmarks.md
  - Development: development.md
  - API reference:
      - reference/index.md
      - estimator: reference/estimator.md
      - quadenv: reference/quadenv.md
      - agents: reference/agents.md
      - estimator_lab: reference/estimator_lab.md
      - studies: reference/studies.md
