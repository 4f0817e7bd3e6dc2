site_name: occluders
site_description: Synthetic-occlusion data augmentation with exact control of the degree of occlusion.
docs_dir: docs
strict: true

theme:
  name: readthedocs

hooks:
  - mkdocs_hooks.py

nav:
  - Home: index.md
  - Guide:
      - Concepts: concepts.md
      - Object occluders: objects.md
      - Aiming at joints: joints.md
      - People as occluders: people.md
      - Video clips: video.md
      - albumentations: albumentations.md
      - PyTorch: torch.md
      - MMPose: mmpose.md
      - Ultralytics: ultralytics.md
      - Robustness evaluation: robustness.md
      - Sensitivity maps: sensitivity.md
      - The synthetic study: synthetic_study.md
      - Reproducing the paper: pose3d.md
      - Benchmarks: benchmarks.md
      - Architecture: architecture.md
  - API reference:
      - Conventions: api/index.md
      - occluders: api/occluders.md
      - occluders.bank: api/bank.md
      - Segment sources: api/sources.md
      - occluders.albumentations: api/albumentations.md
      - occluders.torch: api/torch.md
      - occluders.robustness: api/robustness.md
      - Previews and helpers: api/helpers.md
  - Changelog: changelog.md

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_if_no_docstring: false
            heading_level: 2

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn
