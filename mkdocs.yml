site_name: enginehealth
site_description: Early, explained vibration warnings for the Yanmar TF85 auxiliary diesel engine.
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Using it:
      - Scenarios: scenarios.md
      - Records and formats: records.md
      - Diagnosis: diagnosis.md
      - Outputs and their columns: outputs.md
      - Live monitoring: monitoring.md
      - Severity and trend: severity-trend.md
      - Risk and likelihood: risk.md
      - Fleet and Dask: fleet.md
  - The model:
      - Physics: model.md
      - Integration: integration.md
      - Contacts: contacts.md
      - Modes and the Campbell diagram: modes.md
      - Calibration: calibration.md
      - Parameters: parameters.md
      - Domain notes: domain-notes.md
  - Guarantees: guarantees.md
  - Performance: performance.md
  - Development: development.md
  - Reference:
      - Command line: cli.md
      - Python API: api.md
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - mkdocs-click
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
