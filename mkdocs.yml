# The documentation site: `mkdocs build --strict` (tests/test_docs.py builds it into a temporary
# directory and fails on any warning), `mkdocs serve` to read it locally.
site_name: lccfw
site_description: Layered Cooperative Control, humanoid whole-body coordination learned by black-box policy search
docs_dir: docs
strict: true
theme: readthedocs
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/repo_site.py   # README.md is the home page; the robot and plugin READMEs are pages
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Running lccfw: running.md
  - Configuration: configuration.md
  - Modelling choices: modelling.md
  - Learners: learners.md
  - Controllers and plugins: controllers.md
  - Writing a plugin: plugins.md
  - Same robot in every engine: engines.md
  - Importing a robot: importing.md
  - Robustness: robustness.md
  - Studies: studies.md
  - Reproducing the paper: reproduce.md
  - Seeing the motion: rendering.md
  - Python API: api.md
  - Gymnasium: gymnasium.md
  - Measured results: results.md
  - Speed: speed.md
  - Scaling: scaling.md
  - Layout: layout.md
  - Robot folders (robot.toml): robots/README.md
  - The robot humanoid25: robots/humanoid25/README.md
  - The robot mini13: robots/mini13/README.md
  - Example plugins:
      - lccfw-pdgrav: plugins/lccfw-pdgrav/README.md
      - lccfw-cma: plugins/lccfw-cma/README.md
