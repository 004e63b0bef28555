"""Webhooks: the event log delivered to the home's own systems (a pager, a chat bridge), signed as Standard
Webhooks describes, at least once, from an outbox in the database.

``models`` — subscriptions and their deliveries (the outbox); ``schemas``/``views`` — ``/webhooks``;
``service`` — subscriptions, their URLs' checks and secrets; ``deliverer`` — the one process at a time that
turns new events into deliveries and makes them.
"""
