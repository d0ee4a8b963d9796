# pre-commit install   (dev extra): ruff on every commit, with the project's own ruff and rules
# ([tool.ruff] in pyproject.toml), so that the hook and .ci/run judge alike.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: ruff check
        language: system
        types: [python]
        files: ^(vom_torchrl|benchmarks|tests)/
      - id: trailing-whitespace
        name: no trailing whitespace in tracked text
        entry: python -c "import sys; bad=[f for f in sys.argv[1:] if any(l.rstrip('\n').endswith((' ', '\t')) for l in open(f, encoding='utf-8'))]; print(*bad, sep='\n'); sys.exit(bool(bad))"
        language: system
        types_or: [python, markdown, yaml]
