"""Imports every model so that ``Base.metadata`` is complete (for Alembic and for tests)."""

from shelfscan.db.base import Base
from shelfscan.estimates.models import ItemEstimate, TagEstimate
from shelfscan.jobs.models import Job
from shelfscan.passes.models import Epc, Pass, Read
from shelfscan.sites.models import Item, ReferenceTag, Site, Slot, Tag

__all__ = ["Base", "Epc", "Item", "ItemEstimate", "Job", "Pass", "Read", "ReferenceTag", "Site", "Slot", "Tag", "TagEstimate"]
