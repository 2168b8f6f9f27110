"""refcal: per-pass reader phase calibration from reference tags, then coherent localization across channels."""

__version__ = "0.1.0"
