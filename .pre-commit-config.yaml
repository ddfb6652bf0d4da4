# pre-commit install: the same checks as .ci/run, before each commit
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: ruff check --fix
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: ruff format
        language: system
        types: [python]
      - id: mypy
        name: mypy --strict (installed layout)
        entry: .ci/typecheck
        language: system
        pass_filenames: false
        types: [python]
      - id: import-linter
        name: import layers (lint-imports)
        entry: lint-imports
        language: system
        pass_filenames: false
        types: [python]
