site_name: okbc
site_description: Reinforcement learning with online basis construction
repo_url: ""
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  font: false  # the system's fonts: an offline site fetches nothing
  features:
    - navigation.sections
    - content.code.copy
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            members_order: source
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            separate_signature: true
            show_signature_annotations: true
            merge_init_into_class: true
            filters: ["!^_"]
            extensions:
              - docs/_ext/sphinx_roles.py:SphinxRoles
hooks:
  - docs/_ext/mathml.py
extra_css:
  - stylesheets/okbc.css
markdown_extensions:
  - admonition
  - tables
  - pymdownx.highlight:  # Pygments at build time: highlighted code with no script
      use_pygments: true
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.arithmatex:  # $...$ and $$...$$, made MathML by docs/_ext/mathml.py
      generic: true
  - toc:
      permalink: true
exclude_docs: |
  _ext/
  results/online_basis/design.md
  results/online_basis/findings.md
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Command line: cli.md
  - Files okbc reads: files.md
  - Adding a learner or a basis: extending.md
  - The paper's open choices: choices.md
  - Performance: performance.md
  - API reference:
      - Learners: api/agents.md
      - Bases: api/bases.md
      - Tasks: api/envs.md
      - Experiments: api/experiments.md
  - Reports:
      - The paper reproduced: results/REPORT.md
      - The benchmark: results/BENCHMARK.md
      - "okbc's online basis: optimistic state clustering": results/ONLINE_BASIS.md
      - "Its development log": results/online_basis/second-attempt.md
      - "The first attempt: state clustering": results/online_basis/first-attempt.md
      - The sigma0 sweep: results/sigma0/README.md
