"""Tools run beside the service: the demo (``make run``: ``python -m service.tools.demo``) and chair-sim (a
rosbridge chair simulator, ``wheelchair-nav chair-sim``)."""
