"""Trip reports: the paper's figures (path, L and dL/dt, wheel speeds) for one stored trip.

``service.reports.views.router`` serves them; ``service.reports.render`` draws them (in a separate
process, so it imports neither FastAPI nor the database layer).
"""
