site_name: pmform
site_description: Formation control with obstacle avoidance for teams of robots, on the pymunk physics engine
docs_dir: docs
site_dir: site
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - Scenarios: scenarios.md
  - Scripting: scripting.md
  - Avoidance: avoidance.md
  - Unicycles: unicycles.md
  - Sweeps: sweeps.md
  - Rendering: rendering.md
  - Theory: theory.md
  - Extending: extending.md
  - Architecture: architecture.md
  - Benchmarks: benchmarks.md
