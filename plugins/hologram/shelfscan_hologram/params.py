"""The hologram plugin's parameters (their JSON schema is what the API serves)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class HologramParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    coarse_step_m: float = Field(
        0.03,
        gt=0,
        le=0.5,
        description="grid step of the first, whole-region level; must stay below the main lobe's half width "
        "(about a quarter wavelength, 8 cm at 920 MHz) or the peak can fall between grid points",
    )
    coarse_step_3d_m: float = Field(
        0.05,
        gt=0,
        le=0.5,
        description="the same for a 3D search, where a grid has (size/step)^3 points; the main lobe of a 3D "
        "synthetic aperture is wider across its shorter extent",
    )
    cross_step_factor: float = Field(
        2.0,
        ge=1.0,
        le=5.0,
        description="coarse grid step across the track (depth, height) = this x the along-track step: the "
        "likelihood's peak is several times wider across the track than along it",
    )
    fine_step_m: float = Field(0.002, gt=0, description="refinement stops once the grid step is below this")
    refine_factor: int = Field(2, ge=2, le=10, description="each level divides the grid step by this")
    peaks_refined: int = Field(
        3, ge=1, le=50, description="local maxima of the coarse level refined in parallel"
    )
    rival_ratio: float = Field(
        0.8,
        gt=0,
        le=1,
        description="after each level, stop refining peaks whose likelihood is below this fraction of the best",
    )
    dims: Literal["auto", "2d", "3d"] = Field(
        "auto",
        description="auto: 3D when the antennas that read a tag span a plane (min_3d_aperture_m), "
        "else 2D in the sweep's plane",
    )
    min_range_m: float = Field(0.2, ge=0, description="nearest tag distance from the trajectory searched")
    max_range_m: float = Field(2.5, gt=0, description="farthest tag distance from the trajectory searched")
    along_margin_m: float = Field(0.5, ge=0, description="search this far beyond the trajectory's ends")
    cross_margin_m: float = Field(
        0.5,
        ge=0,
        description="3D: search this far beyond the antennas' span on the second in-plane axis (height)",
    )
    behind_shelf_backs: bool = Field(
        False,
        description="also search behind the layout's shelf backs; off: the depth search stops at the "
        "back panel a tag's shelf has (plus back_margin_m), where a peak is the tag's mirror image",
    )
    back_margin_m: float = Field(
        0.05,
        ge=0,
        description="how far behind a shelf back the search still looks (the survey's and the track's error)",
    )
    min_aperture_m: float = Field(
        0.1, gt=0, description="the antenna must move at least this far while reading a tag to locate it"
    )
    min_3d_aperture_m: float = Field(
        0.2, gt=0, description="extent across the main direction of motion needed for a 3D search"
    )
    line_tolerance_m: float = Field(
        0.02,
        ge=0,
        description="3D without the core's sweeps: when every antenna keeps within this of a straight line, the "
        "coarse level tabulates one 2D hologram per antenna instead of evaluating every read at every 3D grid point",
    )
    pi_ambiguity: Literal["auto", "on", "off"] = Field(
        "auto",
        description="sum doubled phases, so that a reader reporting phi or phi + pi (Impinj) does not break "
        "a channel's coherence: on, off, or auto: when the core's pass calibration found the pass "
        "has the ambiguity (its offsets are mod pi); doubling doubles the phase noise, so off otherwise",
    )
    use_calibration: bool = Field(
        True,
        description="remove the core's pass calibration from the reads it calibrated and sum them coherently "
        "across channels (one group per antenna and calibrated_block_s); off: one group per channel, the "
        "Tagoram baseline (with pi_ambiguity off as well)",
    )
    calibrated_block_s: float = Field(
        2.0,
        gt=0,
        description="calibrated reads add coherently within this stretch of time per antenna (semi-coherent): "
        "the multipath and the track's drift turn their phase slowly along the track",
    )
    min_reads: int = Field(8, ge=3, description="tags with fewer usable reads are not located")
    coarse_max_reads: int = Field(
        512, ge=16, description="the coarse level uses at most this many (merged) reads, evenly spread"
    )
    tag_time_budget_s: float = Field(
        10.0,
        ge=0,
        description="per tag: no refinement level starts after this much time (the coarse level always runs); a "
        "safety net against huge regions, far above what a tag normally takes (well under a second)",
    )
    max_chunk_elements: int = Field(
        1_000_000,
        ge=10_000,
        description="candidates x reads evaluated at once; bounds memory (about 30 bytes each)",
    )
    curvature_step_m: float = Field(0.005, gt=0, description="finite-difference step for the peak's Hessian")
    unresolved_sigma_m: float = Field(
        0.5, gt=0, description="2D: sigma reported along the sweep's up axis, which the phases cannot resolve"
    )

    @model_validator(mode="after")
    def _ranges(self) -> HologramParams:
        if self.max_range_m <= self.min_range_m:
            raise ValueError(f"max_range_m {self.max_range_m} must exceed min_range_m {self.min_range_m}")
        if self.fine_step_m > min(self.coarse_step_m, self.coarse_step_3d_m):
            raise ValueError(
                f"fine_step_m {self.fine_step_m} must not exceed coarse_step_m {self.coarse_step_m} "
                f"or coarse_step_3d_m {self.coarse_step_3d_m}"
            )
        return self
