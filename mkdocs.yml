site_name: misseries
repo_name: misseries
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
extra_javascript:
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
nav:
  - Home: index.md
  - Core:
      - Concepts: concepts.md
      - Theory: theory.md
      - The seed heuristic's bias: bias.md
      - Writing a technique: writing-a-technique.md
      - Testing your estimators: testing.md
      - Allocation: allocation.md
  - Renderer:
      - Rendering a scene: rendering.md
      - Supported XML subset: xml-subset.md
      - Conventions: conventions.md
      - Kernels: renderer-kernels.md
      - BDPT: bdpt.md
      - Ray bundles: raybundle.md
      - Combined renderer: combined.md
      - "Combined renderer: measurements by session": combined-history.md
  - API:
      - Core: api/core.md
      - Allocation: api/allocation.md
      - Renderer: api/renderer.md
