site_name: mitremesh
site_description: Texture-guided mesh refinement by differentiable rendering in Mitsuba 3
site_url: https://mitremesh.github.io/mitremesh/
repo_url: https://github.com/mitremesh/mitremesh
edit_uri: ""
copyright: BSD-3-Clause, the mitremesh developers

# Built strictly by tests/test_docs.py (mkdocs build --strict): a broken link, a missing
# page or an unresolved API reference fails the suite. Install: pip install -e ".[docs]".
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      primary: indigo
      toggle:
        icon: material/brightness-4
        name: light mode

hooks:
  # generated pages (configuration, Python API, command line) and a guide nav that takes
  # new docs/guide/*.md pages without an edit here
  - scripts/mkdocs_hooks.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # the code documents **kwargs by name and leaves types to the signature
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            members_order: source
            show_if_no_docstring: false

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

# Guide pages missing here are appended to "User guide" by the hook; list them here to
# place them.
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Inputs and layouts: guide/inputs.md
      - Backgrounds: guide/backgrounds.md
      - Initial meshes: guide/initial-meshes.md
      - Refining, presets and edge limits: guide/refine.md
      - Relighting: guide/relighting.md
      - Scene XML both ways: guide/scene-xml.md
      - Evaluation and reports: guide/evaluation.md
      - Batch runs and Ray: guide/batch.md
      - Faults and damaged inputs: guide/faults.md
  - Reference:
      - Command line: reference/cli.md
      - Configuration: reference/config.md
      - Python API: reference/api.md
  - Design: design.md
  - Benchmarks: benchmarks.md
  - Changelog: changelog.md
