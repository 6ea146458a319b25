# The documentation site: `make docs` builds it with `mkdocs build --strict` into build/site (a broken link
# or a docstring that does not render fails the build). Pages are docs/*.md; the API reference is
# generated from the package's docstrings by mkdocstrings.
site_name: continuum-arm
site_description: Modal dynamics of variable-length multisection continuum arms (Godage et al., IJRR 2016), as a Python library and an FMI 2.0 co-simulation FMU
docs_dir: docs
site_dir: build/site
strict: true
use_directory_urls: false   # pages open from build/site without a web server

theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - toc.follow
  palette:
    scheme: default
    primary: indigo

extra_css:
  - stylesheets/extra.css

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [fmu_src]
          options:
            docstring_style: null        # the docstrings are prose citing the paper's equations
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true
            show_signature_annotations: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The model: model.md
  - The FMU: fmu.md
  - In FMI tools: hosts.md
  - Scenarios: scenarios.md
  - Coupling: coupling.md
  - Identification: identification.md
  - Control: control.md
  - Design: design.md
  - Performance: performance.md
  - Reliability: reliability.md
  - API reference:
      - Model: api/model.md
      - FMU: api/fmu.md
      - Hosts and systems: api/hosts.md
      - Identification and sweeps: api/identification.md
      - Scenarios: api/scenarios.md
  - Contributing: contributing.md
