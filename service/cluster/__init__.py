"""Several service processes on one database: who drives which floor, and how the others reach it.

See ``service.control.ownership`` for the design.
"""
