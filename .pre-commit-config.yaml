# Git hooks for contributors: `pip install -e '.[dev]' && pre-commit install`.
# The hooks run the ruff of the project's environment (pinned in pyproject.toml), as CI does.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format
        entry: ruff format --force-exclude --check
        language: system
        types_or: [python, pyi]
