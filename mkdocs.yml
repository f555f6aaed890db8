site_name: oc_mappo_jax
site_description: OC-MAPPO multi-UAV cooperative search for a moving target (Wei et al., Drones 2024), in JAX
# a neutral placeholder until the project has its public home (pyproject.toml's [project.urls] too)
site_url: https://oc-mappo-jax.github.io/oc_mappo_jax/
repo_url: https://github.com/oc-mappo-jax/oc_mappo_jax
edit_uri: ""
docs_dir: docs
strict: true
# the README as the home page, experiments/ and pretrained/ READMEs as pages, the version in the footer
hooks:
  - docs/hooks/site.py
exclude_docs: |
  hooks/
  tools/

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - Contents: contents.md
  - Glossary: glossary.md
  - Using oc-mappo: usage.md
  - The model: model.md
  - Architecture: architecture.md
  - Design choices beyond the paper: design-choices.md
  - How a policy is scored: evaluation.md
  - Learning: learning.md
  - Planners at the limit: planners.md
  - The paper's experiments, rerun: experiments.md
  - Trained policies: pretrained.md
  - API: api.md
  - API reference: reference.md
  - Adapters: adapters.md
  - What a run costs: costs.md
  - Performance: performance.md
  - Sweeps: sweeps.md
  - How-tos:
      - Run the paper's experiments: howto/run-the-paper.md
      - Use the environment from your own JAX code: howto/use-the-env.md
      - Fly a policy on your own case: howto/fly-your-own-case.md
      - Write a new policy or planner: howto/write-a-policy.md
      - Add a preset: howto/add-a-preset.md
      - Read a run directory: howto/read-a-run.md
      - Long runs: howto/long-runs.md
  - Known issues: known-issues.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - toc:
      permalink: true
      # GitHub's anchors, which the pages' links use (tests/test_docs.py checks them the same way)
      slugify: !!python/object/apply:pymdownx.slugs.slugify
        kwds:
          case: lower
  - admonition
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 4
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: true
            show_signature_annotations: true
            separate_signature: true
