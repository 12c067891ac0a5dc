"""The thesis' collaborative carrying: scenarios, the formation brain, the run in one process or as processes,
its metrics and plots, and `zenflock push`. May import control, transport, sim, agent and deploy's run room."""
