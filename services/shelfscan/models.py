"""Every table of the service, so that ``Base.metadata`` is complete: for Alembic and for tests.

It sits above the domains and nothing in the service imports it (as the FastAPI template's
``alembic/env.py`` imports the models): each domain owns its models, this only gathers them.
"""

from shelfscan.auth.models import ApiToken
from shelfscan.calibration.models import PassCalibrationRow
from shelfscan.coverage.models import SlotCoverage
from shelfscan.db.base import Base
from shelfscan.epcs.models import Epc
from shelfscan.estimates.models import ItemEstimate, PassErrorModel, TagEstimate
from shelfscan.inventory.models import ItemPosition
from shelfscan.jobs.models import Job
from shelfscan.passes.models import Pass, ReadBlock
from shelfscan.reports.models import Report
from shelfscan.sites.models import Item, ReferenceTag, Site, Slot, Surface, Tag

__all__ = [
    "ApiToken",
    "ItemPosition",
    "Report",
    "Base",
    "Epc",
    "Item",
    "ItemEstimate",
    "Job",
    "Pass",
    "PassCalibrationRow",
    "PassErrorModel",
    "ReadBlock",
    "ReferenceTag",
    "Site",
    "Slot",
    "SlotCoverage",
    "Surface",
    "Tag",
    "TagEstimate",
]
