site_name: jaxbed
site_description: Differentiable particle-resolved solid–liquid simulation in JAX
repo_url: ""
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
nav:
  - Home: index.md
  - Design: design.md
  - Current results: results.md
  - Extending: extending.md
  - Scene-file reference: scene-reference.md
  - API reference:
      - The step: api/step.md
      - Building simulations: api/system.md
      - Scenes and scenarios: api/scene.md
      - Rollouts and gradients: api/rollout.md
      - Contacts: api/contacts.md
      - Calibration: api/calibration.md
