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
hooks:
  - docs/hooks/notebooks.py
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - A Derksen run: tutorials/quickstart.md
      - A friction sweep: tutorials/friction_sweep.md
      - Calibration by gradient: tutorials/calibration.md
  - Design: design.md
  - Current results:
      - Overview: results/index.md
      - Fluid throughput: results/fluid-throughput.md
      - Immersed-boundary drag: results/ibm-drag.md
      - Settling sphere: results/settling-sphere.md
      - Contacts: results/contacts.md
      - Contact modes: results/contact-modes.md
      - Reproduction of the paper: results/reproduction.md
      - The paper's cases like for like: results/like-for-like.md
      - Depth against resolution: results/resolution.md
      - Calibration: results/calibration.md
      - Least squares: results/least-squares.md
      - Speed–accuracy trade-off: results/tradeoff.md
      - Coupling cost: results/coupling-cost.md
      - What a scene requires: results/scene-requirements.md
      - Stability map: results/stability-map.md
      - Compile time: results/compile-time.md
      - Several devices: results/several-devices.md
      - GPU check: results/gpu-check.md
  - Extending: extending.md
  - Scene-file reference: scene-reference.md
  - API reference:
      - The step: api/step.md
      - Building simulations: api/system.md
      - Scenes and scenarios: api/scene.md
      - Rollouts and gradients: api/rollout.md
      - Contacts: api/contacts.md
      - Calibration: api/calibration.md
