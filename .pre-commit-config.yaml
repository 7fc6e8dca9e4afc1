# The checks CI runs, before each commit: `pip install pre-commit && pre-commit install`.
# Local hooks use the tools of the active environment (`pip install -e ".[test]"`), so they match CI.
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
        entry: mypy
        language: system
        types: [python]
        pass_filenames: false
      - id: compileall
        name: compileall
        entry: python -m compileall -q warp_kelvin warp_kelvin_cli.py kernels tests tools
        language: system
        types: [python]
        pass_filenames: false
