# Optional: `pip install pre-commit && pre-commit install` runs these before each commit, with the
# ruff and import-linter of the environment (`pip install -e '.[test]'` pins ruff's version).
# The same checks run in the test suite (tests/test_layout.py), so CI holds them either way.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: lint-imports
        name: import-linter (the layers of docs/layout.md)
        entry: lint-imports --no-cache
        language: system
        pass_filenames: false
        types: [python]
