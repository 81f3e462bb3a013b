# Local hooks (no hook repositories to download): the same ruff and mypy that CI runs.
# Install once with: pip install pre-commit && pre-commit install
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff
        entry: ruff check
        language: system
        types: [python]
      - id: mypy
        name: mypy
        entry: mypy wbc
        language: system
        pass_filenames: false
        types: [python]
