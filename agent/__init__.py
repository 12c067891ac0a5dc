"""One robot's asyncio process: the sense-estimate-control-actuate loop, neighbour table, clocks, watchdogs, failsafes. May import transport, perception, control and sim's Vehicle implementation."""
