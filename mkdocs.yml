# The documentation site: `mkdocs serve` to read it locally, `mkdocs build --strict` (run by the
# test suite) to check it. Pages are Markdown in docs/; the API reference is mkdocstrings'.
site_name: stereo_servo
site_description: Correspondence-free stereo visual servoing of a robot tool tip (W.-C. Chang's method), simulated in MuJoCo
repo_name: stereo_servo
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
nav:
  - Home: index.md
  - Method: method.md
  - Guide:
      - Command line and Python API: guide/cli.md
      - Scenes and their keys: guide/scenes.md
      - Sweeps: guide/sweeps.md
      - Watching and driving: guide/watch.md
      - Calibrating the cameras: guide/calibration.md
      - Extending and layout: guide/extending.md
  - Results:
      - results/index.md
      - The paper's figures: results/paper.md
      - Closed loop: results/closed_loop.md
      - Tangency family: results/tangency.md
      - One-image targets: results/targets.md
      - Controllers compared: results/comparison.md
      - Monte Carlo: results/monte_carlo.md
      - Rotation band: results/rotation_band.md
      - Lens distortion: results/lens.md
      - Calibration: results/calibration.md
      - Realism: results/realism.md
      - Cost per step: results/cost.md
      - Resolution: results/resolution.md
      - Vision: results/vision.md
      - Differential IK: results/ik.md
  - Reliability: reliability.md
  - API reference: api.md
  - Changelog: changelog.md
markdown_extensions:
  - tables
  - admonition
  - attr_list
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
            docstring_style: google
            show_source: false
            show_root_heading: true
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
exclude_docs: |
  *.json
