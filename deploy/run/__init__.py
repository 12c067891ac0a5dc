"""`zenflock run`: one run of a scenario — its plan, the supervisor and its child processes, the recorder, the
outcome and the summary it writes. May import control, perception, transport, sim, agent and deploy's own
scenario, user errors, hosts, metrics and view rooms."""
