# The documentation site: `pip install -e ".[docs]"`, then `mkdocs serve` (http://127.0.0.1:8000)
# or `mkdocs build --strict` (into site/, warnings are errors; .ci/run builds it this way).
site_name: rise-formation-env
site_description: >-
  PettingZoo/Gymnasium environment, reference controllers and benchmark for the leader-follower
  formation controller of Dierks & Jagannathan (IEEE TSMC-B, 2009).
repo_name: rise-formation-env
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  *.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: light mode}

# docs/hooks.py renders the generated tables (config reference, observation fields, controllers and
# variants) from the package's own dataclasses and field tables at build time; nothing generated is committed.
hooks:
  - docs/hooks.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false   # the docstrings give units and shapes; the signatures carry the types
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            extensions:
              - docs/griffe_rst.py:RstToMarkdown

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      anchor_linenums: false
  - pymdownx.inlinehilite
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The environment:
      - Agents, spaces, rewards, episodes: environment.md
      - Scenario files and the config reference: config.md
      - Interface contract: INTERFACE.md
      - Modelling decisions: MODEL.md
  - Controllers and variants: controllers.md
  - Benchmark and leaderboard:
      - Evaluate, reproduce, stress: benchmark.md
      - Leaderboard: leaderboard.md
  - Learning:
      - "Tutorial: your own policy vs NN/RISE": tutorial.md
      - Training baselines and trainers: learning.md
  - Scale-out (sweeps, Ray, tuning): scale-out.md
  - Performance: performance.md
  - Reports:
      - Reproduction of the paper: reproduction.md
      - Gain tuning: tuning.md
  - API reference:
      - Overview: api/index.md
      - Environments: api/envs.md
      - Simulator: api/sim.md
      - Configuration: api/config.md
      - Controllers: api/controllers.md
      - Evaluation and metrics: api/evaluation.md
      - Learning: api/learning.md
      - Scale-out: api/scale-out.md
  - Development:
      - Architecture: ARCHITECTURE.md
      - Maintaining the generated documents: MAINTAINING.md
      - Internal conventions: CONVENTIONS.md
  - Version history: changelog.md
