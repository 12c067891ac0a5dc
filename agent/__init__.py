"""One robot's asyncio process: the sense-estimate-control-actuate loop, neighbour table, clocks, failsafes, the
plug-in contract for estimators and laws (algorithm.py, built-in laws in laws.py), and the robot's links to its hardware
(links/). May import transport, perception and control; never sim/ (the world is another process) or deploy/."""
