"""3-D feature points and camera poses from marked photos (Erdem, §2.1): the driver.

:func:`reconstruct` checks that the marks can determine a shape, runs the paper's
iteration (:mod:`facesdk._paper`) and the refinement that follows it
(:mod:`facesdk._refine`), and returns the result in the head frame (metres, +Y up, +Z
out of the face, +X to the person's left), centred on the 14 points and scaled by the
inter-pupillary distance, as a :class:`~facesdk.reconstruction.Reconstruction` (the
``reconstruction.json`` document). The numeric kernels live in the Rust crate
``facesdk-recon``; the control of the iteration is in Python.

The public names of all four modules are importable from here.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._paper import Marks, PaperOptions, PaperState, fill_from_mean, paper_solution
from ._refine import (
    Fit,
    Params,
    Problem,
    further,
    project_marks,
    refine_solution,
    restored,
    robust_sigma,
    swapped,
)
from ._robust import Start, anatomy_deviations, leave_one_out_starts, plausible, score
from .errors import ReconstructionError
from .landmarks import LANDMARK_INDEX, LANDMARKS
from .marks import Subject, check_ipd_mm, load_marks
from .photos import typical_focal_px
from .reconstruction import Reconstruction, ViewPose, head_frame, load_reconstruction

__all__ = [
    "PaperOptions",
    "Reconstruction",
    "ViewPose",
    "head_frame",
    "load_reconstruction",
    "reconstruct",
]

Array = NDArray[np.float64]
_RP, _LP = LANDMARK_INDEX["right_pupil"], LANDMARK_INDEX["left_pupil"]
#: Leave-one-out starts (the lowest errors) that a solution in doubt is refined from.
_SEARCHED_STARTS = 3
#: How many more least-squares runs a chosen fit that has not converged gets.
_MORE_LEAST_SQUARES = 3
#: The least noise (pixels) the candidates' score is truncated for: marks rounded to
#: whole pixels are no more precise than this.
_MIN_NOISE_PX = 0.15
#: How a candidate fit ranks: not a face, not consistent, marks called wrong, a
#: landmark left out, score (lower first).
_Key = tuple[bool, bool, int, bool, float]
#: Photos whose directions from the head are all within this (degrees) show no depth.
_MIN_SPREAD_DEG = 5.0
#: A landmark's two marks disagree: the one this many times farther, and this many
#: millimetres farther (what the mean head's prediction may be off by), from where the
#: other landmarks put the point is named alone.
_ATTRIBUTE_RATIO = 2.0
_ATTRIBUTE_MM = 15.0


# ------------------------------------------------------------------------ the driver


def _as_subject(
    marks: str | os.PathLike[str] | Mapping[str, Any] | Subject,
    base_dir: str | os.PathLike[str] | None,
) -> Subject:
    if isinstance(marks, Subject):
        return marks
    return load_marks(marks, base_dir=base_dir)


def _check_views(subject: Subject, obs: Array, mask: Array) -> None:
    if len(subject.views) < 2:
        raise ReconstructionError(
            f"{subject.source}: {len(subject.views)} photo(s); at least 2 are needed"
        )
    counts_per_view = mask.sum(axis=1)
    # Spread of each photo's marks: the singular values of the centred marks, from the
    # closed-form eigenvalues of their 2×2 scatter matrices.
    pts = np.where(mask[..., None], obs, 0.0)
    centred = np.where(
        mask[..., None],
        pts - pts.sum(axis=1, keepdims=True) / np.maximum(counts_per_view, 1)[:, None, None],
        0.0,
    )
    sxx, syy = np.sum(centred[..., 0] ** 2, axis=1), np.sum(centred[..., 1] ** 2, axis=1)
    sxy = np.sum(centred[..., 0] * centred[..., 1], axis=1)
    half = np.sqrt(0.25 * (sxx - syy) ** 2 + sxy**2)
    sv0 = np.sqrt(np.maximum(0.5 * (sxx + syy) + half, 0.0))
    sv1 = np.sqrt(np.maximum(0.5 * (sxx + syy) - half, 0.0))
    for f, v in enumerate(subject.views):
        n = int(counts_per_view[f])
        if n < 4:
            raise ReconstructionError(
                f"{subject.source}: view {v.view}: {n} marks; at least 4 are needed"
            )
        if sv0[f] < 1.0 or sv1[f] < 0.02 * sv0[f]:
            raise ReconstructionError(
                f"{subject.source}: view {v.view}: the marks lie on a line or a point, "
                "so they cannot fix the pose of this photo"
            )
    counts = mask.sum(axis=0)
    for n, name in enumerate(LANDMARKS):
        if counts[n] < 2:
            raise ReconstructionError(
                f"{subject.source}: landmark {name} is marked in {int(counts[n])} photo(s); "
                "at least 2 are needed"
            )


def _initial_focal(subject: Subject) -> Array:
    """Known focal lengths, and a typical phone value (26 mm equivalent) elsewhere.

    The start need not be close: the refinement estimates the shared focal length
    (measured on synthetic subjects from 14 mm to 80 mm equivalent lenses).
    """
    return np.array(
        [
            v.focal_px if v.focal_px is not None else typical_focal_px(v.width, v.height)
            for v in subject.views
        ]
    )


def _to_params(state: PaperState, focal: Array) -> Params:
    # Equation (1) in normalized units: p = (c + I·S) / (λ + K·S) with X = S, t = (c, λ).
    # Landmarks the iteration was run without start where the mean head puts them.
    t = np.concatenate([state.c, state.lam[:, None]], axis=1)
    return Params(state.R.copy(), t, fill_from_mean(state.S), focal.copy())


def _normalize(x: Params, ipd_m: float) -> Params:
    """Head frame: centroid at the origin, axes of :func:`head_frame`, IPD to scale."""
    centroid = x.X.mean(axis=0)
    ipd = float(np.linalg.norm(x.X[_LP] - x.X[_RP]))
    if not ipd > 0:
        raise ReconstructionError("the reconstructed pupils coincide; the marks are degenerate")
    s = ipd_m / ipd
    H = head_frame(x.X - centroid)
    X = s * (x.X - centroid) @ H.T
    R = x.R @ H.T
    t = s * (x.t + np.einsum("fij,j->fi", x.R, centroid))
    return Params(R, t, X, x.focal)


def _flat(state: PaperState) -> bool:
    """Whether a paper solution is (nearly) flat: the photos did not show its depth."""
    S = state.S[~np.isnan(state.S[:, 0])]
    sv = np.linalg.svd(S, compute_uv=False)
    return bool(sv[2] < 0.03 * sv[0])


@dataclass(frozen=True)
class _Context:
    """What every stage of one reconstruction needs."""

    subject: Subject
    problem: Problem
    mk: Marks
    focal0: Array
    ipd_m: float
    opts: PaperOptions

    def name(self, k: int) -> tuple[str, str]:
        """(view, landmark) of mark k."""
        return self.subject.views[self.mk.fi[k]].view, LANDMARKS[self.mk.ni[k]]

    def start(self, state: PaperState) -> Params:
        return _normalize(_to_params(state, self.focal0), self.ipd_m)

    def leave_one_out(self, first: Start, best: int) -> list[Start]:
        pr = self.problem
        starts = leave_one_out_starts(
            pr.obs,
            self.mk,
            pr.pp,
            self.focal0,
            self.opts,
            restart=first.state.restarted,
            best=best,
        )
        return [s for s in starts if not _flat(s.state)]


def _in_doubt(ctx: _Context, fit: Fit) -> bool:
    """Whether a refined solution may owe something to a wild mark."""
    if not (fit.converged and fit.consistent and fit.keep.all()) or fit.disagree >= 0:
        return True
    if fit.noise > ctx.opts.search_above_px:
        return True
    deviation, _ = anatomy_deviations(fit.x.X, ctx.ipd_m)
    return bool(deviation.max() > ctx.opts.anatomy_mm)


def _refined(ctx: _Context, first: Start) -> tuple[Fit, Start]:
    """The refined solution: from the paper's solution on all marks, or, when that one is
    in doubt, the best (by :func:`facesdk._robust.score`) of it and the refinements
    from the three best leave-one-out starts."""
    tried: list[tuple[Fit, Start]] = []
    if not _flat(first.state):
        tried.append((refine_solution(ctx.problem, ctx.start(first.state), ctx.opts), first))
    if not tried or _in_doubt(ctx, tried[0][0]):
        for start in ctx.leave_one_out(first, _SEARCHED_STARTS):
            tried.append((refine_solution(ctx.problem, ctx.start(start.state), ctx.opts), start))
    if not tried:
        raise _no_depth(ctx)
    noise = min(max(fit.noise, _MIN_NOISE_PX) for fit, _ in tried)
    truncate = max(ctx.opts.suspect_factor * noise, ctx.opts.suspect_min_px)

    def key(t: tuple[Fit, Start]) -> _Key:
        # A face first: a fit that makes a point implausible (a far-off ear fitting a
        # wrong mark exactly) loses to any fit that does not. Then one that every kept
        # mark agrees with, then the one that calls the fewest marks wrong (a fit that
        # fits a wrong mark by bending a pose puts its neighbours out; borderline marks
        # would cost little in the score alone), then one that keeps every landmark
        # (leaving out a pair is a refusal), then the score.
        fit = t[0]
        wrong, msac = score(ctx.problem, fit, truncate)
        return (
            not plausible(fit, ctx.ipd_m, ctx.opts.anatomy_mm),
            not fit.consistent,
            wrong,
            fit.disagree >= 0,
            msac,
        )

    ranked = sorted(((key(t), t) for t in tried), key=lambda kt: kt[0])
    fit, start = ranked[0][1]
    _refuse_rivals(ctx, [(k, t[0]) for k, t in ranked], truncate)
    fit = restored(ctx.problem, fit, ctx.opts)
    for _ in range(_MORE_LEAST_SQUARES):
        if fit.converged:
            break
        # Started far off (a start a wild mark pulled), the last fit may still be on
        # its way at its iteration limit: go on from where it stopped.
        fit = further(ctx.problem, fit, ctx.opts)
    return fit, start


def _refuse_rivals(ctx: _Context, ranked: list[tuple[_Key, Fit]], truncate: float) -> None:
    """Refuse when a second candidate explains the marks as well with other mistakes.

    Two fits that each call one different set of marks clearly wrong (twice the
    common bound off), are both faces, agree with their kept marks, call as many
    wrong and score within one wrong mark of each other: the marks cannot tell which
    mistake was made (a mark in a profile photo that nearly alone fixes that photo's
    pose can be fitted by turning it, at the price of a neighbour). Naming one would
    be a guess, so all of them are named.
    """
    if len(ranked) < 2:
        return
    pr = ctx.problem

    def clear(fit: Fit) -> frozenset[int]:
        r = np.linalg.norm(project_marks(pr, fit.x)[0], axis=1)
        out = (r > 2.0 * truncate) & (pr.ni != fit.disagree)
        if fit.disagree >= 0:
            out |= pr.ni == fit.disagree
        return frozenset(int(k) for k in np.flatnonzero(out))

    first, best = ranked[0]
    mistakes = clear(best)
    rivals = set(mistakes)
    for other, fit in ranked[1:]:
        if other[:4] != first[:4] or other[4] > first[4] + truncate * truncate:
            continue
        theirs = clear(fit)
        if theirs and theirs != mistakes:
            rivals |= theirs
    if rivals == set(mistakes) or not mistakes:
        return
    names = [ctx.name(k) for k in sorted(rivals, key=lambda k: (ctx.mk.fi[k], ctx.mk.ni[k]))]
    raise ReconstructionError(
        f"{ctx.subject.source}: marks "
        + ", ".join(f"{view}/{landmark}" for view, landmark in names)
        + ": one of them is wrong, and the others agree as well without any one of "
        "them; check them"
    )


def _no_depth(ctx: _Context) -> ReconstructionError:
    return ReconstructionError(
        f"{ctx.subject.source}: the marks do not determine depth; the photos must show "
        "the face from different directions (front, forehead, chin, right, left)"
    )


def _spread_deg(fit: Fit) -> float:
    """The largest angle (degrees) between two photos' directions seen from the head
    (the centroid of its points, a landmark left out of the fit not among them)."""
    x = fit.x
    head = np.delete(x.X, fit.disagree, axis=0) if fit.disagree >= 0 else x.X
    centres = -np.einsum("fji,fj->fi", x.R, x.t) - head.mean(axis=0)
    d = centres / np.linalg.norm(centres, axis=1, keepdims=True)
    return float(np.degrees(np.arccos(np.clip(np.min(d @ d.T), -1.0, 1.0))))


def _check_fit(ctx: _Context, fit: Fit) -> None:
    """Refuse a solution that a mark still disagrees with, that is not a face, or whose
    photos were all taken from one direction."""
    where = ctx.subject.source
    pr = ctx.problem
    if _spread_deg(fit) < _MIN_SPREAD_DEG:
        # Leaving a mark out of photos that show no depth can still give a shape that
        # fits (any shape fits one direction): the cameras then coincide.
        raise _no_depth(ctx)
    if fit.disagree >= 0:
        raise _two_marks_disagree(ctx, fit.x, np.flatnonzero(pr.ni == fit.disagree))
    if not fit.consistent:
        worst = fit.stuck
        view, landmark = ctx.name(worst)
        few = np.count_nonzero(fit.keep & (pr.fi == pr.fi[worst])) <= 4
        raise ReconstructionError(
            f"{where}: view {view}: {landmark} disagrees with the other marks by "
            f"{fit.stud[worst]:.0f} px, and "
            + (
                "the photo has too few marks to leave it out; check it, or mark more "
                "landmarks in this photo"
                if few
                else "too few other marks of it agree to leave it out; check its marks"
            )
        )
    either = swapped(pr, fit, ctx.opts)
    if either:
        # The landmark's marks set aside first (the likelier mistakes), then those that
        # could be wrong instead.
        aside = np.flatnonzero(~fit.keep & (pr.ni == pr.ni[either[0]]))
        named = list(dict.fromkeys([*aside[np.argsort(-fit.stud[aside])], *either]))
        views = [ctx.name(int(k))[0] for k in named]
        landmark = ctx.name(either[0])[1]
        raise ReconstructionError(
            f"{where}: views {', '.join(views[:-1])} and {views[-1]}: the marks of "
            f"{landmark} disagree, and more than one choice of the wrong one fits the "
            "other marks; check them"
        )
    deviation, predicted = anatomy_deviations(fit.x.X, ctx.ipd_m)
    n = int(np.argmax(deviation))
    if deviation[n] > ctx.opts.anatomy_mm:
        of_n = np.flatnonzero(fit.keep & (pr.ni == n))
        away = _distances_mm(ctx, fit.x, of_n, predicted[n])
        view, landmark = ctx.name(int(of_n[np.argmax(away)]))
        raise ReconstructionError(
            f"{where}: view {view}: {landmark} puts the point {deviation[n]:.0f} mm from "
            "where the other landmarks place it on a human face; check this mark"
        )


def _distances_mm(ctx: _Context, x: Params, marks: NDArray[np.intp], point: Array) -> Array:
    """How far (mm at the point's depth) each mark is from the image of ``point``."""
    pr = ctx.problem
    Y = np.einsum("vij,j->vi", x.R[pr.fi[marks]], point) + x.t[pr.fi[marks]]
    uv = x.focal[pr.fi[marks], None] * Y[:, :2] / Y[:, 2:3] + pr.pp[pr.fi[marks]]
    px = np.linalg.norm(uv - pr.obs[marks], axis=1)
    out: Array = px * Y[:, 2] / x.focal[pr.fi[marks]] * 1000.0 * (0.063 / ctx.ipd_m)
    return out


def _two_marks_disagree(ctx: _Context, x: Params, same: NDArray[np.intp]) -> ReconstructionError:
    """The refusal for a landmark whose only two marks disagree, naming the one that is
    farther from where the other landmarks put the point (both when that is unclear)."""
    n = int(ctx.mk.ni[same[0]])
    _, predicted = anatomy_deviations(x.X, ctx.ipd_m)
    away = _distances_mm(ctx, x, same, predicted[n])
    order = np.argsort(-away)
    (v1, landmark), (v2, _) = ctx.name(int(same[order[0]])), ctx.name(int(same[order[1]]))
    where = ctx.subject.source
    first, second = away[order[0]], away[order[1]]
    if first > _ATTRIBUTE_RATIO * second and first - second > _ATTRIBUTE_MM:
        return ReconstructionError(
            f"{where}: view {v1}: {landmark} is {first:.0f} mm from where the other "
            f"landmarks put it, and disagrees with its mark in view {v2} (the only other "
            f"photo that marks it, {second:.0f} mm from there); check it (or mark it in "
            "one more photo)"
        )
    return ReconstructionError(
        f"{where}: views {v1} and {v2}: the two marks of {landmark} disagree and no other "
        "photo marks it; check both (or mark it in one more photo)"
    )


def reconstruct(
    marks: str | os.PathLike[str] | Mapping[str, Any] | Subject,
    *,
    base_dir: str | os.PathLike[str] | None = None,
    refine: bool = True,
    ipd_mm: float | None = None,
    options: PaperOptions | None = None,
) -> Reconstruction:
    """Reconstruct the 14 feature points and every photo's camera (paper §2.1).

    Parameters
    ----------
    marks
        A ``marks.json`` path, a dict in that format, or a :class:`~facesdk.Subject`.
    base_dir
        Folder that relative ``file`` entries of a path or dict are resolved against
        (default: the marks file's folder; the current folder for a dict). A
        :class:`~facesdk.Subject` has its photos resolved already.
    refine
        Follow the paper's iteration with a robust perspective bundle adjustment. With
        ``False`` the paper's result is returned as it is.
    ipd_mm
        Inter-pupillary distance; defaults to the marks file's ``ipd_mm`` (63 mm).
    options
        Settings of the iteration, see :class:`PaperOptions`.

    Returns
    -------
    Reconstruction
        With ``refine`` (the default), a mark that disagrees with the others, however
        far it was clicked, is set aside and named in ``suspect_marks``: the solution
        is the one without it.

    Raises
    ------
    MarksError
        The marks file is malformed.
    ReconstructionError
        The marks do not determine the shape (too few marks, collinear marks, photos
        from one direction), or a mark disagrees with the others and cannot be set
        aside (its landmark is marked in two photos only, or its photo has too few
        marks), or the points are not a human face: the message names the view and
        landmark of the mark to check.
    """
    if not isinstance(refine, (bool, np.bool_)):
        raise ReconstructionError(f"refine: must be True or False, got {refine!r}")
    if options is not None and not isinstance(options, PaperOptions):
        raise ReconstructionError(f"options: must be a PaperOptions, got {type(options).__name__}")
    if ipd_mm is not None:
        ipd_mm = check_ipd_mm(ipd_mm)
    subject = _as_subject(marks, base_dir)
    opts = options or PaperOptions()
    ipd_m = (ipd_mm if ipd_mm is not None else subject.ipd_mm) / 1000.0
    obs = subject.observations()
    mask = ~np.isnan(obs[..., 0])
    _check_views(subject, obs, mask)
    pp = np.array([[v.width / 2.0, v.height / 2.0] for v in subject.views])
    unknown = np.array([v.focal_px is None for v in subject.views])
    focal0 = _initial_focal(subject)

    fi, ni = np.nonzero(mask)
    mk = Marks.of(fi, ni)
    obs_v = obs[fi, ni]
    problem = Problem(fi, ni, obs_v, pp, unknown)
    ctx = _Context(subject, problem, mk, focal0, ipd_m, opts)
    state, iterations = paper_solution(obs_v, mk, pp, focal0, opts)
    if not np.isfinite(state.err):
        raise ReconstructionError(
            f"{subject.source}: the paper's iteration did not produce a finite result"
        )
    first = Start(state, iterations, np.zeros(fi.shape[0], dtype=bool))
    refine_iterations = 0
    if refine:
        fit, start = _refined(ctx, first)
        _check_fit(ctx, fit)
        x, keep, converged = fit.x, fit.keep, fit.converged
        refine_iterations = fit.iterations
    else:
        start = _paper_only(ctx, first)
        x, keep = ctx.start(start.state), ~start.dropped
        converged = start.state.converged
    x = _normalize(x, ipd_m)
    r, Y = project_marks(problem, x)
    if not (np.all(np.isfinite(r)) and np.all(Y[:, 2] > 0)):
        raise ReconstructionError(
            f"{subject.source}: the reconstruction put points behind a camera"
        )
    norms = np.linalg.norm(r, axis=1)
    order = np.argsort(-norms)
    if refine:
        flagged = order[~keep[order]]
    else:
        threshold = max(
            opts.suspect_factor * robust_sigma(norms[keep], _sub(problem, keep)),
            opts.suspect_min_px,
        )
        flagged = order[~keep[order] | (norms[order] > threshold)]
    suspects = [
        {"view": view, "landmark": landmark, "residual_px": float(norms[k])}
        for k in flagged
        for view, landmark in [ctx.name(int(k))]
    ]
    rms = float(np.sqrt(np.mean(norms[keep] ** 2)))
    views = []
    for f, v in enumerate(subject.views):
        sel = fi == f
        views.append(
            ViewPose(
                v.view,
                v.width,
                v.height,
                x.R[f],
                x.t[f],
                float(x.focal[f]),
                bool(unknown[f]),
                {LANDMARKS[n]: float(e) for n, e in zip(ni[sel], norms[sel], strict=True)},
            )
        )
    return Reconstruction(
        points=x.X,
        views=tuple(views),
        rms_px=rms,
        iterations=start.iterations,
        converged=converged,
        refined=refine,
        refine_iterations=refine_iterations,
        paper_rms_px=float(start.state.err),
        suspect_marks=suspects,
        ipd_mm=ipd_m * 1000.0,
    )


def _sub(pr: Problem, keep: NDArray[np.bool_]) -> Problem:
    return Problem(pr.fi[keep], pr.ni[keep], pr.obs[keep], pr.pp, pr.unknown_focal)


def _paper_only(ctx: _Context, first: Start) -> Start:
    """The paper's solution for ``refine=False``: on all marks, or without the one mark
    whose absence at least halves the error, when the first solution is far above the
    noise, has a mark that stands out or is flat (a landmark's only two marks are
    never left out: there would be no point)."""
    opts = ctx.opts
    flat = _flat(first.state)
    if not flat:
        norms = np.linalg.norm(project_marks(ctx.problem, ctx.start(first.state))[0], axis=1)
        threshold = max(opts.suspect_factor * robust_sigma(norms, ctx.problem), opts.suspect_min_px)
        if first.state.err <= opts.search_above_px and not np.any(norms > threshold):
            return first
    for start in ctx.leave_one_out(first, 1):
        if start.dropped.sum() == 1 and (flat or start.state.err < 0.5 * first.state.err):
            return start
    if flat:
        raise _no_depth(ctx)
    return first
