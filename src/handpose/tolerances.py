"""Numerical tolerances, kept in one place.

Lengths are fractions of the object's size (the largest extent of its hull's bounding box),
so the same rules hold for a 2 cm die and a 30 cm bottle; forces are fractions of the
object's weight Mg. The few absolute ones say their unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    """Tolerances used across handpose.

    Attributes:
        contact_distance: largest allowed distance of a requested contact from the surface,
            as a fraction of the object size.
        contact_separation: smallest allowed distance between two contacts, as a fraction
            of the object size (closer ones count as coincident).
        collinear: smallest allowed distance of the contacts from their best-fit line, as a
            fraction of the object size.
        centroid_on_com: distance between the contact centroid and the COM, as a fraction
            of the object size, below which every posture is optimal (theorem's degenerate
            case).
        vertical: ``hypot(n_x, n_y)`` below which a normal counts as parallel to Z (the
            contact-frame azimuth is then undefined and set to 0).
        on_edge: barycentric weight below which a projected point counts as lying on a
            facet's edge or vertex.
        on_surface: distance from the hull, as a fraction of the object size, below which a
            requested point lies on it and is kept as given (re-projecting a projected
            contact returns it unchanged, so a grasp re-solved from its JSON is the same).
        off_surface: distance from the hull, as a fraction of the object size, above which
            a requested point counts as outside it (its normal is then the direction from
            the surface to the point).
        ray_exit: cosine between a unit ray and a hull facet's outward normal above which
            the ray can leave the hull through that facet (at or below: the ray runs along
            the facet's plane or enters through it, and that facet is not its exit).
        merge: distance, as a fraction of the mesh's extent, below which two vertices are
            one (trimesh merges at an absolute 1e-8 in the file's units otherwise).
        degenerate_facet: area, as a fraction of size**2, below which a hull facet is
            dropped as degenerate (two coincident or three collinear corners).
        flat: hull volume over size**3 below which the mesh counts as flat.
        convex_volume: relative difference between a closed mesh's volume and its hull's
            below which the mesh counts as convex.
        air: distance from the mesh's real surface, as a fraction of the object size,
            above which a contact placed on the hull of a non-convex mesh touches air.
        tip_fit: how deep, as a fraction of the fingertip radius, a planned fingertip sphere
            on the real surface may reach into the surface around its contact (scan noise and
            the facets of a curved surface; a concavity narrower than the tip is refused).
        size_warn_small: object size [m] below which a scale mistake is suspected.
        size_warn_large: object size [m] above which a scale mistake is suspected.
        angle: slack [rad] on the ranges of the posture angles (phi in [0, pi] ...).
        rank: singular value, relative to the largest, below which a matrix direction
            counts as null (rank decisions, pseudo-inverses).
        cone_solve: relative accuracy of the exact cone programs (forces at a posture, the
            margin programs, every single Clarabel solve).
        cone_sweep: relative accuracy of the posture sweep, which only ranks directions.
        screen_bound: relative slack of the planner's push-free bound: a candidate skips the
            pushed screen only when its bound exceeds the cost it must beat by more than this
            share (far above the sweep's accuracy ``cone_sweep``, so that the solvers'
            rounding never skips a candidate the pushed screen would have ranked higher).
        cone_margin: friction-cone margin (in units of Mg, over pushes and squeezes with
            |(u, a)| <= 1) above which a grasp counts as able to hold. The margin is the
            least cone slack of the margin program's point, evaluated from the rows (not
            the solver's reported optimum), so a grasp without a strictly feasible posture
            gets a rounding error, never more, on any machine; and it is far above the cone
            solvers' accuracy, so the posture it certifies is feasible for them too.
        mu_zero: friction coefficient below which a contact is frictionless: no real
            contact is that slippery (lubricated steel is ~0.05), and narrower cones are a
            normal force to within the solvers' accuracy.
        refine: relative decrease of V per step below which the posture refinement stops.
        ik_position: [m] largest fingertip position error of a valid hand configuration.
        ik_converged: [m] the IK's own stopping threshold on the fingertip error.
        ik_stall: change of the pad / rest-posture error per IK step below which the
            lower IK levels count as stalled.
        joint_limit: [rad] distance from a joint limit below which the joint is at it.
        pad: slack on the dome test of a fingertip contact (a cosine).
        push_balance: largest residual of the push response's balance ``L R - support``,
            relative to the support's largest entry, for it to balance every push.
        antipodal: ``1 + u . Z`` below which a push direction counts as pointing down (the
            smallest turn taking it up is then computed as a special case).
        opposition_tie: difference of two contacts' opposition scores (cosines) below which
            they tie for the thumb (the higher contact index is then tried first).
        plan_clearance: margin, as a fraction of the fingertip radius, that a planned grasp
            keeps beyond what a solve accepts: every non-fingertip link this far from the
            object, every two fingers this far apart (a solve accepts >= 0 and no
            intersection), so that a planned grasp re-solved from rounded contacts holds.
        plan_reach: [m] margin below ``ik_position`` that a planned grasp's fingertip errors
            keep (a solve accepts errors below ``ik_position``).
        plan_pad: [rad] margin inside the pad cone that a planned grasp's contacts keep.
        coplanar: difference of two hull facets' plane keys (unit normal, offset as a fraction
            of the object size) below which they are one plane (the clearance's facet
            planes; the keys are rounded at this resolution).
        penetration: depth, as a fraction of the object size, that a link mesh fcl finds
            intersecting the object is reported at least at (when no probe of it lies inside
            the hull), so an intersection always has a negative clearance.
        ik_abort: [m] fingertip error above which an IK start still is after ``ABORT_AFTER``
            iterations, and is given up for the other finger assignments.
        ik_polish: [m] fingertip error below which the IK's pads may stop improving (the
            targets are then polished alone).
        lsq_floor: smallest damping of a least-squares level, relative to the trace of its
            ``B B^T`` (keeps the damped system invertible; also the null-space projector's).
        piece_volume: volume, as a fraction of the unit extent cubed, below which a convex
            piece of a decomposition is dropped (slivers MuJoCo cannot weigh).
        view_still: [m, or rad] largest change of a pose entry over an animation below which a
            link gets no animation track.
        torque_slack: relative slack on a joint's torque limit: ``|tau| <= limit (1 + slack)``
            holds it (the forces come from the cone solvers, accurate to ``cone_solve``).
        zero_stiffness: smallest eigenvalue of the grasp's rotational stiffness, relative to
            the forces times the largest lever arm, below which the stiffness counts as 0.
        allowed_direction: distance of a unit push direction from the directions that
            frictionless contacts allow (a subspace) below which it lies in them.
        no_tangential: friction limit ``mu f_n``, relative to the largest force entry (or
            Mg), below which a contact counts as carrying no tangential force (usage 0).
        ray_boundary: slack, relative to a cone block's largest entry, within which a
            point of a push's ray counts as on the cone's boundary (push capacity).
        cone_safe: accuracy at which an almost-solved (Clarabel) or stalled (batch) cone
            program's answer is still accepted.
        cone_retry: accuracy a Clarabel solve that stalled short of a tighter one is
            retried at (Clarabel's own default).
        ipm_floor: floor under square roots and divisions of nonnegative quantities in the
            batch interior-point solver.
        ipm_interior: how far inside the cones the batch solver's start must be, else it
            is shifted in.
        ipm_regularization: diagonal regularization of the batch solver's reduced KKT
            matrix, relative to its trace over its size.
        ipm_refine_below: share of the starting complementarity below which the batch
            solver refines its KKT solves.
        numeric_gtol: gradient norm at which the numeric cross-check of the paper's posture
            (BFGS on V scaled to ~1) stops.
        exit_tie: [object sizes] ray crossings this close count as one (two pieces that
            touch), where the planner's rays exit the object.
        ray_start_hull: [object sizes] depth inside the hull at which a planner's ray starts.
        ray_start_mesh: [object sizes] depth inside the real mesh at which a planner's ray
            starts (deeper than on the hull: a mesh's facets are less exact).
        idle_force: [Mg] a planned contact force below which the planner's balanced moves
            take the contact's inward normal as its force direction (no direction to keep).
        sim_drift: [m] largest COM displacement from the start, at the end, of a simulated
            case that holds (:mod:`handpose.sim.run`; the check's criteria are absolute).
        sim_turn: [rad] largest rotation from the start, at the end, of a case that holds.
        sim_creep: [m/s] largest COM displacement over the last creep window, per second.
        sim_lost_force: [Mg] a pad pressing with less than this share of the weight after
            the gravity ramp has lost its contact.
        sim_fallen: [m] COM displacement at which a case stops as fallen (it has failed).
        sim_unit_normal: largest | |n| - 1 | of a normal the check is given as a unit vector.
        sim_settle: share of each criterion's limit (drift, turn, creep; the lost-contact
            force, inverted) that a still case, its measured rates extrapolated to the end of
            the run, may use for it to stop early as held.
        sim_settle_torque: margin below the torque limit, as a share of it, that the largest
            torque a still case asked for must keep for it to stop early as held.
        sim_tip_room: [m] how far a convex piece of a simulated decomposition may reach into
            a fingertip's sphere at its planned contact (or past the contact's tangent plane)
            before the check cuts the fingertip's room out of it.
    """

    contact_distance: float = 0.10
    contact_separation: float = 1e-3
    collinear: float = 1e-3
    centroid_on_com: float = 1e-9
    vertical: float = 1e-12
    on_edge: float = 1e-9
    on_surface: float = 1e-12
    off_surface: float = 1e-6
    ray_exit: float = 1e-12
    merge: float = 1e-9
    degenerate_facet: float = 1e-14
    flat: float = 1e-9
    convex_volume: float = 1e-6
    air: float = 0.02
    tip_fit: float = 0.05
    size_warn_small: float = 0.005
    size_warn_large: float = 2.0
    angle: float = 1e-12
    rank: float = 1e-10
    cone_solve: float = 1e-9
    cone_sweep: float = 1e-6
    screen_bound: float = 1e-4
    cone_margin: float = 1e-6
    mu_zero: float = 1e-3
    refine: float = 1e-9
    ik_position: float = 1e-4
    ik_converged: float = 1e-7
    ik_stall: float = 1e-4
    joint_limit: float = 1e-12
    pad: float = 1e-9
    antipodal: float = 1e-6
    push_balance: float = 1e-9
    opposition_tie: float = 1e-9
    plan_clearance: float = 0.01
    plan_reach: float = 5e-5
    plan_pad: float = 0.01
    # geometry/, core/ (contacts, grasp), hand/, io/viewer
    coplanar: float = 1e-9
    penetration: float = 1e-8
    ik_abort: float = 1e-3
    ik_polish: float = 1e-4
    lsq_floor: float = 1e-12
    piece_volume: float = 1e-6
    view_still: float = 1e-4
    torque_slack: float = 1e-9
    zero_stiffness: float = 1e-9
    # friction/
    allowed_direction: float = 1e-9
    no_tangential: float = 1e-9
    ray_boundary: float = 1e-9
    cone_safe: float = 1e-6
    cone_retry: float = 1e-8
    ipm_floor: float = 1e-300
    ipm_interior: float = 1e-8
    ipm_regularization: float = 1e-13
    ipm_refine_below: float = 1e-5
    # core/posture, geometry/surface
    numeric_gtol: float = 1e-13
    exit_tie: float = 1e-6
    ray_start_hull: float = 1e-9
    ray_start_mesh: float = 1e-6
    idle_force: float = 1e-6
    # sim/
    sim_drift: float = 0.002
    sim_turn: float = math.radians(2.0)
    sim_creep: float = 0.0005
    sim_lost_force: float = 0.01
    sim_fallen: float = 0.02
    sim_unit_normal: float = 1e-6
    sim_settle: float = 0.5
    sim_settle_torque: float = 0.05
    sim_tip_room: float = 1e-5


tol = Tolerances()
