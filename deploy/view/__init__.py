"""The live and replayed 3-D view of a run (Rerun, the [view] extra) and the Foxglove scene of its log: feeds,
server and what each kind of run looks like. May import transport, control and deploy's scenario, run and carry
rooms; only live_view.py and carry_live_view.py import rerun."""
