# Table of contents (Jupyter Book 1, sphinx-external-toc format jb-book).
# Only list files that exist: a missing file fails the build, and tests/test_book_config.py checks
# both directions (every entry exists; every notebooks/*.md chapter is listed here).
# To add a chapter: write notebooks/NN_name.md (jupytext MyST header) and add `- file: notebooks/NN_name`
# (no extension) under its part.
format: jb-book
root: book/intro
parts:
  - caption: Foundations
    chapters:
      - file: notebooks/01_sac
  - caption: Components
    chapters:
      - file: notebooks/02_simba
      - file: notebooks/03_representation
      - file: notebooks/04_replay
      - file: notebooks/05_roser
  - caption: Evidence
    chapters:
      - file: notebooks/06_our_runs
      - file: notebooks/07_evidence
  - caption: Instructor guide
    chapters:
      - file: book/instructor/index
        sections:
          - file: book/instructor/assignments
          - file: book/instructor/teaching
  - caption: Reference
    chapters:
      - file: book/glossary
      - file: book/pseudocode
      - file: notebooks/A1_hyperparameters
      - file: notebooks/A2_environments
      - file: book/metrics
      - file: notebooks/A3_explorers
      - file: book/api
  - caption: Back matter
    chapters:
      - file: book/execution
      - file: book/references
