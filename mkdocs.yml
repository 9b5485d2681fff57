# The docs site: `make docs` (mkdocs build --strict; `make test` builds it too, so a broken link fails CI).
# reference/config.md and benchmarks.md are written at build time by docs/gen_pages.py (mkdocs-gen-files).
site_name: pico_dist
site_description: Distributed training and ablation platform for PICO, single-stage 6DoF surgical-instrument pose estimation
docs_dir: docs
strict: true
exclude_docs: |
  *.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_pages.py

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite

nav:
  - Home: index.md
  - Guide:
      - Training and configs: training.md
      - Sweeps: sweeps.md
      - Tracking with MLflow: tracking.md
      - The real-time path: realtime.md
      - Data and the synthetic benchmark: data.md
      - Deployment (Docker, Kubernetes): deployment.md
      - The GPU check: gpu-check.md
      - Tests: testing.md
  - Design:
      - The SurgRIPE data set: design/data.md
      - Geometry and pose encoding: design/geometry.md
      - The network: design/network.md
      - The loss terms: design/losses.md
      - The official metrics: design/metrics.md
      - Known traps of the stack: design/stack.md
  - Reference:
      - Config reference: reference/config.md
      - Benchmarks: benchmarks.md
      - Running the benchmarks: running-benchmarks.md
      - Dependencies: dependencies.md
