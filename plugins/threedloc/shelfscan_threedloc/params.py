"""The parameters of ``3dloc``: the one place their defaults and bounds live (the core validates them)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .sweeps import SweepSettings

#: No reported one-sigma uncertainty is smaller than this (the fits' own covariances ignore model error).
MIN_SIGMA_M = 0.005


class ThreeDLocParams(BaseModel):
    """Parameters of ``3dloc``; defaults are the paper's choices where it makes one."""

    model_config = ConfigDict(extra="forbid")

    window_m: float = Field(0.15, gt=0, description="Algorithm 1 window width w (paper: 15 cm, Fig. 12)")
    suppression: bool = Field(True, description="run Algorithm 1 (multipath suppression)")
    # A sweep gives only a handful of windows per tag, on which a one-class SVM with a small nu
    # flags at most one window and which one is erratic; nu = 0.5 lets it flag the outer half and
    # the two significance guards below decide which of those are outliers (tests/bench measure it).
    svm_nu: float = Field(0.5, gt=0, le=1, description="OneClassSVM nu on the window slopes")
    svm_gamma: float = Field(
        0.3, gt=0, description="OneClassSVM RBF gamma on slopes in units of their robust spread"
    )
    min_relative_slope_deviation: float = Field(
        0.25,
        ge=0,
        description="an SVM-rejected window is removed only if its slope is this far from the median",
    )
    min_slope_sigmas: float = Field(
        3.0,
        ge=0,
        description="an SVM-rejected window is removed only if its slope is this many standard errors off",
    )
    max_pair_spacing_wavelengths: float = Field(
        0.25, gt=0, le=0.25, description="largest pair spacing in wavelengths (Eq. 3 needs <= 1/4)"
    )
    min_pair_spacing_m: float = Field(
        0.01, ge=0, description="smallest pair spacing; shorter pairs are noise"
    )
    min_points: int = Field(10, ge=3, description="fewest AoA points for a tag's line")
    max_foot_outside_sweep_m: float = Field(
        1.0,
        ge=0,
        description="a line whose foot point x0 lies farther than this past either end of its sweep "
        "is unusable (a flattened profile; inf: keep every line, as the paper)",
    )
    refine_cos: bool = Field(
        True,
        description="refit Eq. 4/8 on cos(theta) residuals, where phase noise is additive (False: cot, as Eq. 6/8)",
    )
    weighted_fit: bool = Field(
        True,
        description="weight AoA points by their inverse variance in Eq. 6/8 (False: the paper's plain LS)",
    )
    height_outlier_m: float = Field(
        0.1, gt=0, description="height residual treated as an outlier in the flip fit"
    )
    flip_min_cost_ratio: float = Field(
        1.25,
        ge=1,
        description="without verification: the runner-up flip state's "
        "height cost must be this many times the best's",
    )
    verify_flip_on_horizontal: bool = Field(
        True,
        description="try every flip state the heights allow and keep the one that best explains all "
        "tags' horizontal point sets (False: the heights alone decide, Sec. IV-C-1)",
    )
    flip_tie_ratio: float = Field(
        1.01,
        ge=1,
        description="with verification, a runner-up flip state within "
        "this factor of the best horizontal cost makes the flip state undecided",
    )
    flip_candidate_ratio: float = Field(
        1.3,
        ge=1,
        description="flip states within this factor of the best "
        "height cost are tried on the horizontal sweep",
    )
    loss: Literal["linear", "soft_l1", "huber", "cauchy"] = Field(
        "linear", description="least-squares loss of Eq. 8 (linear: the paper's sum of squares)"
    )
    loss_scale: float = Field(
        0.1, gt=0, description="residual (cos or cot) at which a robust loss starts to bend"
    )
    case_margin_rad: float = Field(0.35, ge=0, le=np.pi / 2, description="widening of Fig. 6's case range")
    search_radius_m: float = Field(0.25, gt=0, description="X-Y search radius around the per-tag estimate")
    fit_tags: Literal["target", "all"] = Field(
        "all",
        description="tags in Eq. 8: the target array's (the paper) or every array tag of the item "
        "heard on the sweep, placed by the rigid layout around the target array",
    )
    tag_weighting: Literal["none", "line_variance"] = Field(
        "line_variance",
        description="scale each tag's points in Eq. 8 by the inverse variance of its own line's "
        "distance d0 (none: every tag counts by its number of points)",
    )
    max_tag_weight_ratio: float = Field(
        100.0, ge=1, description="with line_variance, the largest ratio between two tags' weights"
    )
    refine: Literal["none", "rigid_phase"] = Field(
        "rigid_phase",
        description="after Eq. 8: rigid_phase refines the pose by the coherent phase likelihood "
        "of all array tags' reads under the rigid layout (beyond the paper); it also decides the flip "
        "states the heights leave open (none: the paper's pose)",
    )
    polarization_sign: Literal[-1, 0, 1] = Field(
        1,
        description="rigid_phase: the round-trip polarisation phase 2 psi of each linear tag under the "
        "circularly polarised antenna, from the layout's dipole axes: +1 or -1 by the antenna's "
        "handedness (+1 as the simulator's), 0 leaves it out",
    )
    refine_tilt: bool = Field(
        False, description="rigid_phase also fits two small tilts (6 pose parameters, not 4)"
    )
    refine_radius_m: float = Field(
        0.2, gt=0, description="rigid_phase: horizontal search half-width around the Eq. 8 pose"
    )
    refine_height_m: float = Field(0.04, ge=0, description="rigid_phase: vertical search half-width")
    refine_step_m: float = Field(
        0.03,
        gt=0,
        le=0.05,
        description="rigid_phase: grid spacing in translation "
        "(below lambda/8: the likelihood repeats every lambda/2 in range)",
    )
    refine_yaw_range_deg: float = Field(
        180.0,
        ge=0,
        le=180,
        description="rigid_phase: yaw search half-width "
        "(180: every heading; Eq. 8's rotation angle is often off by tens of degrees)",
    )
    refine_yaw_step_deg: float = Field(10.0, gt=0, description="rigid_phase: grid spacing in yaw")
    refine_tilt_deg: float = Field(
        4.0, ge=0, description="rigid_phase with refine_tilt: tilt search half-width"
    )
    refine_coarse_read_step: int = Field(8, ge=1, description="rigid_phase: the grid uses every n-th read")
    refine_min_sigma_m: float = Field(
        MIN_SIGMA_M, gt=0, description="rigid_phase: floor of the reported sigma"
    )
    refine_all_flips: bool = Field(
        True,
        description="rigid_phase with verify_flip_on_horizontal: all six flip states are refined, not only "
        "those within flip_candidate_ratio on the heights, and the phase likelihood decides (beyond the paper)",
    )
    refine_depth_search_m: float = Field(
        0.6,
        ge=0,
        description="rigid_phase: also search the likelihood's lobes up to this far nearer the track "
        "than the refined pose (grids every refine_radius_m), and keep the nearest lobe within "
        "refine_depth_lobe_tolerance of the best (a reflection only adds path, so a wall's images lie "
        "deeper than the box); 0 is off",
    )
    refine_depth_lobe_tolerance: float = Field(
        0.03,
        ge=0,
        description="rigid_phase with refine_depth_search_m: a nearer lobe whose likelihood is within "
        "this of the best is preferred",
    )
    use_calibration: bool = Field(
        False,
        description="rigid_phase: remove the pass calibration's reader offsets (PassData.calibration, "
        "modulo 2 pi) so that a tag's reads through one antenna share one unknown phase across channels "
        "(off: one per channel, as a hologram)",
    )
    orientation_min_probability: float = Field(
        0.95,
        ge=0,
        le=1,
        description="rigid_phase: the orientation is reported only when the posterior of its flip state "
        "(from the rigid phase likelihood and its phase noise) reaches this; below, the item keeps its "
        "position and its orientation is ambiguous, given as the candidates with their probabilities",
    )
    orientation_candidate_min_probability: float = Field(
        0.001,
        ge=0,
        le=1,
        description="rigid_phase: flip states less probable than this are left out of the candidates",
    )

    def sweep_settings(self) -> SweepSettings:
        return SweepSettings(
            max_pair_spacing_wavelengths=self.max_pair_spacing_wavelengths,
            min_pair_spacing_m=self.min_pair_spacing_m,
            suppression=self.suppression,
            window_m=self.window_m,
            svm_nu=self.svm_nu,
            svm_gamma=self.svm_gamma,
            min_relative_slope_deviation=self.min_relative_slope_deviation,
            min_slope_sigmas=self.min_slope_sigmas,
            min_points=self.min_points,
            weighted_fit=self.weighted_fit,
            refine_cos=self.refine_cos,
            max_foot_outside_m=self.max_foot_outside_sweep_m,
        )
