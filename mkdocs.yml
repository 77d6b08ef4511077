site_name: THICK toolkit
site_description: THICK hierarchical world models (Gumbsch et al., ICLR 2024) as Gymnasium tasks and SB3-compatible agents
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  # No web fonts: the site builds and reads without network (system fonts).
  font: false
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
  palette:
    primary: indigo

# docs/ also holds the build's own code, not pages.
exclude_docs: |
  hooks.py
  render_images.py

hooks:
  - docs/hooks.py

# A broken link, a missing page or anchor fails the (strict) build.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              # types live in the signatures, not repeated in the docstrings
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Environments:
      - environments/index.md
      - MiniHack: environments/minihack.md
      - Visual Pin Pad: environments/pinpad.md
      - Sawyer (Multiworld): environments/sawyer.md
      - Corridor: environments/corridor.md
      - KeyCorridor: environments/keycorridor.md
  - Agents: agents.md
  - Planning: planning.md
  - THICK for any SB3 agent: wrappers.md
  - Datasets: datasets.md
  - Sweeps and statistics: sweeps.md
  - Runs and reliability: runs.md
  - Paper vs release: paper-vs-release.md
  - Reference:
      - Configuration: reference/configuration.md
      - Command line: reference/cli.md
      - API: reference/api.md
      - Code layout: reference/layout.md
  - Results:
      - results/index.md
      - Demo: results/demo.md
      - Environments (thick bench env): results/env.md
      - World model (thick bench world-model): results/world-model.md
      - Agent updates (thick bench update): results/update.md
      - FLOP floor (thick bench floor): results/floor.md
      - Context quality (thick bench contexts): results/contexts.md
      - Learning comparison (thick compare): results/compare.md
      - Planning speed (thick bench plan): results/plan.md
      - Zero-shot planning (thick bench zero-shot): results/zero-shot.md
      - Exploration coverage (thick bench coverage): results/coverage.md
      - PinPad protocol: results/pinpad-protocol.md
      - Learning MiniHack tasks (thick bench horizon): results/horizon.md
      - Release fidelity (issue 43): results/release-fidelity.md
      - KeyCorridor horizon series (thick bench horizon --series): results/horizon-series.md
      - Wrappers for SB3 agents (thick bench wrappers): results/wrappers.md
      - Director: results/director.md
      - Ray Tune backend: results/ray.md
  - Changelog: changelog.md
