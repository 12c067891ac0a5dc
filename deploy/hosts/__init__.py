"""Where a run's processes live: hosts of a multi-host layout, Linux network namespaces for them, and ArduCopter
SITL firmware launched per agent. May import transport and deploy's scenario and user errors."""
