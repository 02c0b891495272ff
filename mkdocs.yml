# The documentation site: `make docs` builds it into out/site (strict: a warning is an error).
site_name: sphere_rotors
site_description: >-
  Motion planning for a spherical rolling robot driven by two internal rotors (Morinaga, Svinin,
  Yamamoto, IEEE T-RO 2014), validated in MuJoCo and logged to Rerun.
docs_dir: docs
site_dir: out/site
strict: true
use_directory_urls: false
exclude_docs: |
  *.py
theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
  palette:
    primary: indigo
markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_reference.py
  - literate-nav:
      nav_file: SUMMARY.md
  - mkdocs-jupyter:
      execute: true
      include_source: true
      allow_errors: false
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            extensions:
              - docs/griffe_sphinx_roles.py:SphinxRoles
            members_order: source
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            merge_init_into_class: true
            heading_level: 1
