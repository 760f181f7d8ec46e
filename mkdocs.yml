# The documentation site: `.venv/bin/mkdocs build --strict` (the `docs` extra) writes site/.
# It works offline: no CDN fonts, no external scripts, the offline plugin for file:// use.
# Generated at build time by scripts/mkdocs_hooks.py: the CLI reference (from argparse),
# the HTTP reference and openapi.json (from the daemon's app), the store-format and galvo
# protocol pages (from storage/FORMAT.md and drivers/GALVO_PROTOCOL.md), the figures
# (scripts/docs_figures.py, from the simulated lab) and the equations (MathML).
site_name: fluxprobe
site_description: Passive ultra-wideband single-photon flux probing, as a lab's everyday software
docs_dir: docs
site_dir: site
use_directory_urls: false
strict: true

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      primary: indigo
      toggle: {icon: material/brightness-4, name: light mode}

hooks:
  - scripts/mkdocs_hooks.py

extra:
  # search under file:// (the offline plugin would load a shim from a CDN instead)
  polyfills:
    - assets/javascripts/iframe-worker-local.js

plugins:
  - search
  - offline
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]  # fluxprobe/ links each room: the wheel's layout
          options:
            docstring_style: numpy
            show_root_heading: true
            show_source: false
            heading_level: 3
            members_order: source
            separate_signature: true
            show_signature_annotations: true

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

validation:
  omitted_files: info
  absolute_links: info
  unrecognized_links: warn
  anchors: warn

exclude_docs: |
  bench/*.json
  gen/**/*.md

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Probe a PTU file: tutorials/probe-ptu.md
      - Scan → image → video: tutorials/imaging.md
      - Passive NLOS video: tutorials/nlos.md
      - Run the daemon for a lab: tutorials/daemon.md
      - The daemon, step by step: server.md
      - Work from Python and the HTTP client: tutorials/python.md
      - Deploy on more machines: deploy.md
      - "Real hardware: galvo controller, markers": hardware.md
  - Reference:
      - Command line: reference/cli.md
      - HTTP API: reference/http-api.md
      - Python API: reference/python-api.md
      - Store formats: reference/store-format.md
      - Galvo serial protocol: reference/galvo-protocol.md
      - Scenes of the simulated lab: scenes.md
  - How it works:
      - The method: how-it-works/method.md
      - Architecture: architecture.md
      - The browser console: console.md
      - "Adaptive plans, dark streams, videos": probe-notes.md
      - "The flux you are shown: non-negative kernels": shown-flux.md
      - "Streams of any size": streams.md
      - "Dead-time compensation at imaging scale": how-it-works/deadtime-imaging.md
  - Measured:
      - Performance: performance.md
      - Reconstruction benchmark: bench/reconstruction.md
      - Experiments (seed G.1–G.4, E.2.3): experiments.md
      - Reliability: reliability.md
      - Status: status.md
