"""shelfscan: finds RFID-tagged items in 3D from the reads of robot passes."""

__version__ = "0.1.0"
