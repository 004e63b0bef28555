"""Imports every ORM model so ``Base.metadata`` is complete (Alembic's env.py and tests use it)."""

from service.alerts.models import AlertRecord
from service.chairs.models import ChairRecord, ChairStatus
from service.cluster.models import ClusterMemberRecord, ControlRequestRecord, FloorLeaseRecord, ServiceLeaseRecord
from service.db import Base
from service.events.models import EventRecord, EventSequenceRecord
from service.floorplans.models import FloorPlanRecord
from service.routines.models import OccurrenceRecord, RoutineRecord, RoutineSkipRecord
from service.trips.models import TelemetrySampleRecord, TripRecord, TripSource, TripStatus
from service.webhooks.models import WebhookDeliveryRecord, WebhookRecord

__all__ = [
    "AlertRecord",
    "Base",
    "ChairRecord",
    "ChairStatus",
    "ClusterMemberRecord",
    "ControlRequestRecord",
    "EventRecord",
    "EventSequenceRecord",
    "FloorLeaseRecord",
    "FloorPlanRecord",
    "OccurrenceRecord",
    "RoutineRecord",
    "RoutineSkipRecord",
    "ServiceLeaseRecord",
    "TelemetrySampleRecord",
    "TripRecord",
    "TripSource",
    "TripStatus",
    "WebhookDeliveryRecord",
    "WebhookRecord",
]
