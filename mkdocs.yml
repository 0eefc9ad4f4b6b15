# Documentation site: `mkdocs build --strict` (tests/test_docs_build.py) or `mkdocs serve`.
# The pages are the Markdown files of docs/; the API reference is rendered by mkdocstrings
# from the docstrings (griffe reads them statically: nothing of mwsim, numba kernels
# included, is imported to build the site).
site_name: mwsim
site_description: Bubbles and droplets with non-pairwise Morse-Witten contacts
docs_dir: docs
strict: true
theme:
  name: mkdocs
  navigation_depth: 3

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - admonition
  - attr_list
  - def_list

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_if_no_docstring: false
            filters: ["!^_"]
            heading_level: 2

validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
  nav:
    omitted_files: warn
    not_found: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Scenario files: scenarios.md
      - "Compression: foams across gas fraction": compression.md
      - "Elastic moduli: G, K and the 6×6 C": moduli.md
      - "Quasi-static shear: yield stress and plastic events": shear.md
      - Runs and trajectories: trajectories.md
      - Bubble dynamics: dynamics.md
      - Models and their parameters: models.md
      - Views and figures: views.md
      - Parameter sweeps: sweeps.md
      - Capillary photographs: analysis.md
      - Surface Evolver cross-check: evolver.md
      - The model error of a result: model-error.md
  - Theory:
      - Overview and units: theory.md
      - The Morse-Witten law: morse-witten.md
      - The extended Morse-Witten law: mw-extended.md
      - The Green's function: green-function.md
      - The energy form and the packing problem: energy.md
      - "Capillary train: Bo → 0 closed forms": capillary.md
      - "Appendix A: a train bubble with gravity": appendix-a.md
      - "Appendix B: depletion between bubbles": appendix-b.md
      - Misprints and disagreements: paper-errata.md
  - Developer guide:
      - Design and layering: design.md
      - The engine's algorithms: engine.md
      - The periodic box (shear, tilt): box.md
      - Contact laws (adding one): laws.md
      - The numba cache: numba-cache.md
      - Performance and targets: performance.md
      - Benchmark report: benchmarks.md
  - API reference:
      - Overview: api/index.md
      - mwsim.engine: api/engine.md
      - mwsim.dynamics: api/dynamics.md
      - mwsim.models: api/models.md
      - mwsim.geometry: api/geometry.md
      - mwsim.theory: api/theory.md
      - mwsim.scenes: api/scenes.md
      - mwsim.protocols: api/protocols.md
      - mwsim.io: api/io.md
      - mwsim.views: api/views.md
      - mwsim.analysis: api/analysis.md
      - mwsim.evolver: api/evolver.md
      - mwsim.sweeps: api/sweeps.md
      - mwsim.bench: api/bench.md
