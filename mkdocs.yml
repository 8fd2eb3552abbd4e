# `make docs` builds this site into site/ (mkdocs' built-in theme: its assets ship in the
# package, nothing is fetched when building or reading it). The results pages' tables are
# rendered from the benches' JSON in docs/ by the hook.
site_name: Manway
site_description: Open digital-twin operator console for nozzle dam work in a PWR steam generator
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false
theme:
  name: mkdocs
  highlightjs: false
  locale: en
hooks:
  - tools/docs_results.py
markdown_extensions:
  - tables
  - toc:
      permalink: false
nav:
  - Home: index.md
  - Operator guide: operator.md
  - Architecture: architecture.md
  - The stop path: stop-path.md
  - Campaigns on a Ray cluster: cluster.md
  - REST API: api.md
  - Python client: client.md
  - Site files: site.md
  - Results:
      - Twin speed: results/twin.md
      - Base placement and navigation: results/placement.md
      - Passage through the man-way: results/passage.md
      - Perception: results/perception.md
      - The console under load: results/console.md
      - The whole task: results/evaluation.md
      - Campaign report (manway evaluate): evaluation.md
validation:
  links:
    not_found: warn
    absolute_links: info
    unrecognized_links: warn
