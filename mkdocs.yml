# The rubjax documentation site: `.venv/bin/mkdocs serve` (live preview at
# http://127.0.0.1:8000) or `.venv/bin/mkdocs build --strict` (into build/site).
# Needs the `docs` extra: pip install -e '.[docs]'.
site_name: rubjax
site_description: Differentiable, vectorised JAX simulator of rotor/stator rub with torsion
docs_dir: docs
site_dir: build/site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

# docs/hooks/ holds the build's own code, not pages; the notebooks are added
# from notebooks/ by that hook (and the nav extended with any unlisted page).
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/rubjax_site.py

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      # executed at build time (the repository stores them without outputs);
      # RUBJAX_DOCS_EXECUTE=false renders them as found (the tests pass
      # already executed copies through RUBJAX_DOCS_NOTEBOOKS)
      execute: !ENV [RUBJAX_DOCS_EXECUTE, true]
      allow_errors: false
      kernel_name: python3
      include_source: true
      # nav titles from the file names (the hook), not the long H1 titles
      ignore_h1_titles: true
      # rendered notebooks are kept by content hash, so `mkdocs serve` does not
      # rerun them on every edit; RUBJAX_DOCS_CACHE=false for a fresh run
      cache: !ENV [RUBJAX_DOCS_CACHE, true]
      cache_dir: build/mkdocs-jupyter-cache
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # Parameters documented in groups ("model, contact: ...") and
            # parameters without annotations render fine; griffe's warnings
            # about them would fail the strict build.
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            show_symbol_type_heading: true
            show_if_no_docstring: false
            filters: ["!^_"]

nav:
  - Home: index.md
  - Guide:
      - model.md
      - reproduction.md
      - identification.md
      - sensitivity.md
      - reliability.md
      - files.md
      - architecture.md
  - API reference:
      - api/index.md
      - api/simulation.md
      - api/params.md
      - api/models.md
      - api/sweeps.md
      - api/periodic.md
      - api/attractors.md
      - api/sensitivity.md
      - api/classification.md
      - api/runup.md
      - api/identification.md
      - api/plot.md
      - api/figures.md
      - api/examples.md
