# Read the Docs: builds the documentation the way tests/docs/test_docs_build.py does
# (pyproject.toml's docs extra, Sphinx with warnings as errors).
version: 2
build:
  os: ubuntu-24.04
  tools:
    python: "3.11"
sphinx:
  configuration: docs/conf.py
  fail_on_warning: true
python:
  install:
    - method: pip
      path: .
      extra_requirements:
        - docs
