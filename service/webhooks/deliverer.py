"""The webhook deliverer: a thread of each service process, of which one at a time — the holder of the lease row
``scheduler_lease['webhooks']`` — turns new events into deliveries and makes them.

**An outbox.** Every WEBHOOK_POLL_S the holder reads, for each enabled subscription, the events numbered above
its cursor and stores one delivery per event of a type it wants, advancing the cursor in the same
transaction: what is to be sent is in the database before anything is sent, so a restart or a kill -9 loses
nothing, and no event is queued twice for a subscription (the cursor, and a unique index behind it). It then
sends the deliveries that are due, each in its own request, outside any transaction, and records the answer.
A delivery sent but not recorded (the process died in between) is sent again: **at least once**, with the
event's number as the idempotency key (``webhook-id: msg_<number>``, the same on every attempt).

**Standard Webhooks.** Body ``{"type", "timestamp", "data"}`` (the event as ``GET /events`` sends it), headers
``webhook-id``, ``webhook-timestamp`` and ``webhook-signature: v1,<base64 HMAC-SHA256 of id.timestamp.body>``
signed by the ``standardwebhooks`` package; during a rotation a second signature with the previous secret.
2xx is delivered; 410 Gone disables the subscription; anything else (3xx too: redirects are never followed,
a redirect could lead off the allowed hosts), a timeout or a refused connection is retried after
WEBHOOK_RETRY_BASE_S, doubling to at most an hour, ±50 % jitter, until WEBHOOK_RETRY_FOR_S after the event.

**Never from the control plane.** This thread has its own two connections and its own HTTP client; a receiver
that never answers holds up only its own delivery (WEBHOOK_TIMEOUT_S), a few at a time.
"""

from __future__ import annotations

import datetime as dt
import logging
import random
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from urllib.parse import urlsplit

import httpx
from prometheus_client import Counter, Gauge
from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker
from standardwebhooks import Webhook

from service.cluster import service_leases as leases
from service.cluster.leases import process_identity
from service.db import unit_of_work, utcnow
from service.events import log as event_log
from service.metrics import sample_value
from service.poller import PollingThread
from service.settings import Settings
from service.webhooks import service as webhooks
from service.webhooks.models import DeliveryStatus, WebhookDeliveryRecord, WebhookRecord

log = logging.getLogger(__name__)

LEASE_NAME = "webhooks"
#: Seconds the delivering process holds its lease between renewals (renewed at every look).
LEASE_S = 10.0
#: Deliveries sent at once, and taken per look.
SENDERS = 4
BATCH = 100
#: What became of one attempt (the label of wheelchair_nav_webhook_deliveries_total).
OUTCOMES = ("delivered", "retried", "failed")
#: Longest wait between two attempts, s.
MAX_RETRY_S = 3600.0


@dataclass(frozen=True)
class Attempt:
    delivery_id: int
    webhook_id: int
    event_id: int
    event_time: dt.datetime
    attempts: int
    url: str
    body: str
    secrets: tuple[str, ...]


class WebhookDeliverer(PollingThread):
    thread_name = "webhook-deliverer"
    failures_metric = ("wheelchair_nav_webhook_look_failures_total", "looks of the webhook deliverer that failed")

    def __init__(self, settings: Settings, *, session_factory: sessionmaker[Session] | None = None,
                 clock: Callable[[], dt.datetime] = utcnow) -> None:
        super().__init__(settings, session_factory)
        self.clock = clock
        self.holder = process_identity(settings.node_name) + ":webhooks"
        self._pool = ThreadPoolExecutor(SENDERS, thread_name_prefix="webhook-send")
        self._http = httpx.Client(timeout=settings.webhook_timeout_s, follow_redirects=False,
                                  headers={"User-Agent": "wheelchair-nav webhooks"})
        self.holding = False
        self.deliveries = Counter("wheelchair_nav_webhook_deliveries_total",
                                  "webhook delivery attempts by this process, by outcome", ["outcome"],
                                  registry=self.metrics)
        for outcome in OUTCOMES:
            self.deliveries.labels(outcome=outcome)
        Gauge("wheelchair_nav_webhook_delivering",
              "1 if this process holds the lease and makes the deliveries (one process at a time does)",
              registry=self.metrics).set_function(lambda: int(self.holding))
        self.oldest_pending_s = 0.0
        Gauge("wheelchair_nav_webhook_oldest_pending_seconds",
              "age of the oldest delivery not yet taken (as of the delivering process's last look; 0 elsewhere)",
              registry=self.metrics).set_function(lambda: self.oldest_pending_s if self.holding else 0.0)

    # ----- life cycle -------------------------------------------------------------------------------------

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop looking. Not held up by a receiver that does not answer: a send still under way after
        ``timeout_s`` is left (its delivery is sent again by whoever delivers next, with the same id)."""
        super().stop(timeout_s)
        self._pool.shutdown(wait=False, cancel_futures=True)
        if self.holding:
            try:
                with unit_of_work(self._session_factory) as session:
                    leases.release(session, self.holder, LEASE_NAME)  # another process takes over at once
            except Exception:
                log.warning("could not give up the webhook lease; it lapses in %g s", LEASE_S)
        self._http.close()
        self.dispose()

    @property
    def outcomes(self) -> dict[str, int]:
        """Delivery attempts by outcome, as the metrics count them."""
        return {outcome: int(sample_value(self.metrics, "wheelchair_nav_webhook_deliveries_total",
                                          {"outcome": outcome})) for outcome in OUTCOMES}

    def period_s(self) -> float:
        return self.settings.webhook_poll_s

    def failure_message(self) -> str:
        return f"the webhook deliverer's look failed; it looks again every {self.settings.webhook_poll_s:g} s"

    def poll(self) -> None:
        self.look()

    # ----- one look ---------------------------------------------------------------------------------------

    def look(self) -> int:
        """Take or renew the lease; if held, queue new events and send what is due. Deliveries attempted."""
        now = self.clock()
        with unit_of_work(self._session_factory) as session:
            # Without a subscription nothing is written: not even the lease (one read a look, in every process).
            if session.scalar(select(WebhookRecord.id).where(WebhookRecord.enabled.is_(True)).limit(1)) is None:
                if self.holding:
                    self.holding = not leases.release(session, self.holder, LEASE_NAME)
                return 0
            self.holding = leases.try_acquire(session, self.holder, now, LEASE_S, LEASE_NAME)
        if not self.holding:
            return 0
        self._queue_new_events(now)
        due = self._due(now)
        for finished in self._pool.map(self._send, due):
            self._record(*finished)
        return len(due)

    def _queue_new_events(self, now: dt.datetime) -> None:
        with unit_of_work(self._session_factory) as session:
            hooks = list(session.scalars(select(WebhookRecord).where(WebhookRecord.enabled.is_(True))))
            for hook in hooks:
                events = event_log.read_after(session, hook.cursor, 1000)
                wanted = set(hook.event_types or [])
                for event in events:
                    if wanted and event.type not in wanted:
                        continue
                    session.add(WebhookDeliveryRecord(
                        webhook_id=hook.id, event_id=event.id, event_type=event.type, body=event.webhook_body(),
                        status=DeliveryStatus.PENDING.value, attempts=0, next_attempt_at=now,
                        created_at=event.timestamp))
                if events:
                    hook.cursor = events[-1].id

    def _due(self, now: dt.datetime) -> list[Attempt]:
        table = WebhookDeliveryRecord
        with unit_of_work(self._session_factory) as session:
            rows = session.execute(
                select(table, WebhookRecord).join(WebhookRecord, WebhookRecord.id == table.webhook_id)
                .where(table.status == DeliveryStatus.PENDING.value, table.next_attempt_at <= now,
                       WebhookRecord.enabled.is_(True))
                .order_by(table.next_attempt_at, table.id).limit(BATCH)).all()
            oldest = session.scalar(select(table.created_at).where(table.status == DeliveryStatus.PENDING.value)
                                    .order_by(table.created_at).limit(1))
            self.oldest_pending_s = 0.0 if oldest is None else max(0.0, (now - oldest).total_seconds())
            attempts = []
            for delivery, hook in rows:
                signing = [hook.secret]
                if hook.previous_secret and hook.previous_secret_until and hook.previous_secret_until > now:
                    signing.append(hook.previous_secret)
                attempts.append(Attempt(delivery.id, hook.id, delivery.event_id, delivery.created_at,
                                        delivery.attempts, hook.url, delivery.body, tuple(signing)))
            return attempts

    def _send(self, attempt: Attempt) -> tuple[Attempt, int | None, str | None]:
        """POST one delivery; (attempt, HTTP status or None, what went wrong or None)."""
        host = urlsplit(attempt.url).hostname or ""
        try:
            webhooks.check_host(attempt.url, self.settings)  # the allow-list may have changed since it was made
        except Exception as refused:
            return attempt, None, f"not sent: {getattr(refused, 'problems', [((), str(refused))])[0][1]}"
        message_id = f"msg_{attempt.event_id}"
        sent_at = dt.datetime.now(dt.UTC)
        signature = " ".join(Webhook(secret).sign(message_id, sent_at, attempt.body) for secret in attempt.secrets)
        headers = {"content-type": "application/json", "webhook-id": message_id,
                   "webhook-timestamp": str(int(sent_at.timestamp())), "webhook-signature": signature}
        try:
            response = self._http.post(attempt.url, content=attempt.body.encode(), headers=headers)
        except httpx.HTTPError as error:
            return attempt, None, f"{type(error).__name__} calling {host}: {error}"[:500]
        if 200 <= response.status_code < 300:
            return attempt, response.status_code, None
        return attempt, response.status_code, f"{host} answered {response.status_code}"

    def _record(self, attempt: Attempt, status: int | None, error: str | None) -> None:
        now = self.clock()
        table = WebhookDeliveryRecord
        values: dict[str, object] = {"attempts": attempt.attempts + 1, "last_attempt_at": now, "last_status": status,
                                     "last_error": error}
        gone = status == 410
        if error is None:
            values.update(status=DeliveryStatus.DELIVERED.value, delivered_at=now, next_attempt_at=None)
            outcome = "delivered"
        elif gone or (now - attempt.event_time).total_seconds() >= self.settings.webhook_retry_for_s:
            values.update(status=DeliveryStatus.FAILED.value, next_attempt_at=None)
            outcome = "failed"
        else:
            wait = min(self.settings.webhook_retry_base_s * 2 ** attempt.attempts, MAX_RETRY_S)
            values["next_attempt_at"] = now + dt.timedelta(seconds=wait * random.uniform(0.5, 1.5))
            outcome = "retried"
        with unit_of_work(self._session_factory) as session:
            session.execute(update(table).where(table.id == attempt.delivery_id, table.status ==
                                                DeliveryStatus.PENDING.value).values(**values)
                            .execution_options(synchronize_session=False))
            if gone:
                session.execute(update(WebhookRecord).where(WebhookRecord.id == attempt.webhook_id).values(
                    enabled=False, disabled_reason=f"the receiver answered 410 Gone at {now:%Y-%m-%d %H:%M:%S} UTC "
                    "(it asks for no more deliveries); enable it again with PATCH once it wants them")
                    .execution_options(synchronize_session=False))
        self.deliveries.labels(outcome=outcome).inc()
        if outcome != "delivered":
            log.info("webhook %s, event %s: %s (%s)", attempt.webhook_id, attempt.event_id, outcome, error)
