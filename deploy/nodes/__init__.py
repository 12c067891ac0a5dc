"""One process of a swarm as a robot's computer starts it: `zenflock agent` (with its own cameras), `zenflock
world`, `zenflock router`. May import agent, sim, transport and deploy's scenario, run and user errors."""
