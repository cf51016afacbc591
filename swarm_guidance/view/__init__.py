"""The operator's view: a read-only web page of a live service (`serve --view`, `fly --view`)
or of a recorded run (`swarm-guidance view RUN_DIR`); see docs/view.md."""
