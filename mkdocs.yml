# The docs site: `mkdocs build --strict` (make docs; .ci/run builds it into a temporary folder).
site_name: evofeat
site_description: Evolution strategies for robot control with self-supervised feature extractors (Milano & Nolfi)
docs_dir: docs
site_dir: site
exclude_docs: |
  settings_table.py
extra_css:
  - stylesheets/extra.css  # code blocks wrap rather than clip
theme:
  name: material
  features:
    - navigation.sections
    - toc.follow
    - content.code.copy
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: false  # `train`, as the page's intro says where to import it from
            heading_level: 3
            members_order: source
            filters: ["!^_"]
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - pymdownx.superfences
nav:
  - Home: index.md
  - Usage: usage.md
  - Design: design.md
  - Benchmarks: benchmarks.md
  - Python API: api.md
  - Topics:
      - Strategies: strategies.md
      - MuJoCo: mujoco.md
      - Errors: usage-errors.md
      - Extras: usage-extras.md
      - Python habits: python-api-habits.md
      - Report figures: report-figures.md
      - Estimates: estimates.md
      - Reproduction: reproduction.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
