"""The control plane: everything that drives the chairs, behind one interface (``service.control.client``).

``local`` (the control plane: trip lifecycle, the supervisor of stranded trips, the calls it answers),
``thread`` (its own thread and event loop), ``capacity`` (how many chairs drive at once, in what order, and
loans), ``floor`` (one loop per floor ticking its chairs through ``planner.Fleet``), ``preflight`` (the
planner's dry run before a chair moves), ``store`` and ``writer`` (the control plane's one database thread),
``ownership`` (which floors this process drives: leases and fencing), ``drivers`` (simulated and rosbridge
chairs), ``metrics``; ``process`` (the control plane in a child process, and the service's proxy for it),
``wiring`` and ``hosts`` (starting it). The API side imports ``client`` and ``hosts`` only.
"""
