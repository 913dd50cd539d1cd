# The documentation site: `make docs` builds it into site/ (the suite builds it with
# --strict, so a broken link or docstring fails CI). MkDocs + mkdocstrings, as Equinox,
# Diffrax and Optimistix do: the pages are the Markdown files already in docs/, the API
# reference is rendered from the docstrings (Google style), and mkdocs-jupyter renders the
# committed notebooks with their outputs without executing them.
site_name: dynamo
site_description: Differentiable robot dynamics from Lagrangians, in JAX
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false
      include_source: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false  # the signatures carry the annotations
            show_source: false
            show_root_heading: false
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Guide: guide.md
  - Your robot: robots.md
  - Systems: systems.md
  - Identification: identification.md
  - Closed forms: closed_forms.md
  - Tuning: tuning.md
  - Inverse kinematics: inverse_kinematics.md
  - Devices: devices.md
  - Notebooks:
      - PHANToM: notebooks/phantom.ipynb
      - C-arm: notebooks/carm.ipynb
      - Continuum robot: notebooks/continuum.ipynb
      - Flexible-joint parallel manipulator: notebooks/flexpar.ipynb
      - Identification: notebooks/identification.ipynb
      - ITAE tuning: notebooks/itae_tuning.ipynb
      - Your robot: notebooks/your_robot.ipynb
      - Identify your robot: notebooks/identify_your_robot.ipynb
  - API reference:
      - dynamo: api/dynamo.md
      - dynamo.systems: api/dynamo.systems.md
      - dynamo.forms: api/dynamo.forms.md
      - dynamo.fast: api/dynamo.fast.md
      - dynamo.identify: api/dynamo.identify.md
      - dynamo.tune: api/dynamo.tune.md
      - dynamo.kinematics: api/dynamo.kinematics.md
      - dynamo.sharding: api/dynamo.sharding.md
      - dynamo.errors: api/dynamo.errors.md
  - Records:
      - Performance: performance.md
      - Numerics: numerics.md
      - Runtime settings: runtime.md
      - Errata: errata.md
      - Errors: errors.md
      - Architecture: architecture.md
      - Testing: testing.md
      - Changelog: changelog.md
