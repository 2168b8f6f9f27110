"""The ``3dloc`` localizer: Algorithm 2 of 3DLoc as a shelfscan plugin.

Per item with tag arrays (``layout.json`` ``array``/``index``): the vertical sweep gives every tag's
height; the heights give the flip state and the target array (``arrays``, Eq. 7); the horizontal
sweep gives the target array's centre and rotation angle (``array_fit``, Eq. 5, 8); and those give
the centroid and full orientation (``centroid``, Eq. 9). Tags outside such items are located one by
one, height from the vertical sweep and X-Y from the horizontal one.

Extensions beyond the paper, each behind a parameter so its effect can be measured:
``weighted_fit`` (AoA points weighted by their inverse variance), ``refine_cos`` (Theorem 1 and
Eq. 8 fitted on ``cos theta`` residuals, where phase noise is additive; the paper's ``cot`` fit
shrinks ``d0`` under noise), ``verify_flip_on_horizontal`` (every flip state the heights allow is
carried through Eq. 8 and the one whose pose best explains all array tags' horizontal point sets
wins), ``fit_tags="all"`` (Eq. 8 over every array tag of the item under the rigid layout, not
only the target array's: the array facing the track anchors the pose when the target array faces
away), ``tag_weighting="line_variance"`` (each tag's points in Eq. 8 scaled by the inverse variance
of its own line's ``d0``, so profiles multipath bent count less) and the significance guards of
Algorithm 1 (``min_relative_slope_deviation``, ``min_slope_sigmas``), and ``refine="rigid_phase"``
(after Eq. 8, the pose is refined by the coherent phase likelihood of all array tags' raw reads
under the rigid layout, which also decides the flip states the heights leave open;
``rigid_refine``). Setting them to ``False``/0/``"target"``/``"none"`` gives the paper's method as
written.

Documented fallbacks: a pass without a vertical or a horizontal sweep, an item without arrays, a flip
state neither sweep decides, or no level array with two tags on the horizontal sweep give
``NotLocated(kind="item")`` with the reason. An unread target array falls back to another level
array (the top/bottom one, which the paper notes fixes the rotation angle as well). Under
``--plugin auto`` the plugin accepts only the tags of tag-array items, and only on a pass with a
vertical sweep (:meth:`ThreeDLocLocalizer.accepts`); the rest, and what it cannot locate, go on
down the chain.

The class is a thin shell: the numerics are pure functions in ``sweeps`` (AoA lines), ``item_pose``
(Algorithm 2 per item, with ``flip_pose`` and ``pose_choice``) and ``bare_tag``.
"""

from __future__ import annotations

from collections import defaultdict

from shelfscan.localize.api import LocalizationResult, NotLocated, PassData, Progress, TagEstimate
from threadpoolctl import threadpool_limits

from . import __version__
from .bare_tag import locate_bare_tag
from .item_pose import locate_item
from .params import ThreeDLocParams
from .sweeps import best_lines

__all__ = ["ThreeDLocLocalizer", "ThreeDLocParams"]


class ThreeDLocLocalizer:
    """3DLoc: AoA from a moving antenna, Algorithm 1, and calibration by three orthogonal tag arrays."""

    name = "3dloc"
    version = __version__
    Params = ThreeDLocParams
    #: 3DLoc needs tag arrays under a vertical and a horizontal sweep (shelfscan.localize.conformance)
    conformance_scene = "raster-arrays"
    #: first in auto: it alone gives tag-array items their orientation
    auto_order = 10
    auto_reason = "tags of tag-array items, on a pass with a vertical sweep (3DLoc's setting)"

    def accepts(self, data: PassData) -> frozenset[str]:
        """The read tags of items with tag arrays, when the pass has a vertical sweep for their heights."""
        if not any(s.kind == "vertical" for s in data.sweeps):
            return frozenset()
        arrays = {t.epc for item in data.items.values() if item.has_arrays for t in item.tags}
        return frozenset(arrays & set(data.epcs()))

    def localize(
        self, data: PassData, params: ThreeDLocParams | None = None, progress: Progress | None = None
    ) -> LocalizationResult:
        # The likelihood's matrix products are small: BLAS threads cost more than they save, and on
        # a busy 2-core host they made one box take 61 s instead of 4 s (measured).
        with threadpool_limits(limits=1, user_api="blas"):
            return self._localize(data, params if params is not None else ThreeDLocParams(), progress)

    def _localize(self, data: PassData, p: ThreeDLocParams, progress: Progress | None) -> LocalizationResult:
        settings = p.sweep_settings()
        vertical = [s for s in data.sweeps if s.kind == "vertical"]
        horizontal = [s for s in data.sweeps if s.kind == "horizontal"]
        # Without both sweeps nothing can be located (every item and tag gets its reason below), so
        # the AoA lines, the expensive part on long passes, are not computed at all.
        both = bool(vertical) and bool(horizontal)
        v_lines = best_lines(data.groups, vertical, settings) if both else {}
        h_lines = best_lines(data.groups, horizontal, settings) if both else {}
        reads = defaultdict(int)
        for tl in list(v_lines.values()) + list(h_lines.values()):
            reads[tl.epc] += tl.reads_used

        result = LocalizationResult()
        covered: set[str] = set()
        item_ids = sorted(data.items)
        for k, item_id in enumerate(item_ids):
            item = data.items[item_id]
            outcome = locate_item(
                item, vertical, horizontal, v_lines, h_lines, p, data.groups, data.calibration
            )
            if isinstance(outcome, NotLocated):
                result.not_located.append(outcome)
            else:
                # the item estimate carries what tags cannot give the core: the orientation
                est = outcome.estimate
                result.items.append(est)
                for t in item.tags:
                    if t.epc in v_lines or t.epc in h_lines:
                        result.tags.append(
                            TagEstimate(
                                t.epc,
                                est.position_m + outcome.rotation @ t.offset_m,
                                est.sigma_m.copy(),
                                est.quality,
                                reads[t.epc],
                                covariance_m2=None if est.covariance_m2 is None else est.covariance_m2.copy(),
                            )
                        )
                        covered.add(t.epc)
            if progress is not None:
                progress(k + 1, len(item_ids))

        for epc in data.epcs():
            if epc in covered:
                continue
            est = locate_bare_tag(epc, v_lines, h_lines, vertical, reads[epc])
            (result.not_located if isinstance(est, NotLocated) else result.tags).append(est)
        return result
