# pre-commit (https://pre-commit.com): `pip install pre-commit && pre-commit install`.
# The same checks as scripts/test, with the versions pinned in requirements-dev.txt.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy
        entry: scripts/typecheck
        language: system
        types: [python]
        pass_filenames: false
