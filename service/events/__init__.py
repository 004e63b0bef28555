"""The event log and its stream: every change a caregiver's screen or a webhook must hear of, in commit order.

``models`` — the ``events`` table and its counter; ``log`` — appending (in the writer's own transaction) and
reading; ``hub`` — one poller per process fanning new events out to its streams; ``views`` — ``GET /events``
(Server-Sent Events).
"""
