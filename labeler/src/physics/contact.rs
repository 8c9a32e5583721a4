//! Table contacts that cover the whole support polygon.
//!
//! parry builds a convex–plane manifold from only the first four vertices of the hull face
//! most aligned with the plane (a TODO in `ConvexPolyhedron::local_support_feature`), so a
//! cylinder's 32-gon cap is held up by four arbitrary rim vertices, or none of the lowest ones:
//! it sinks, will not stand on its cap and slides off a 10° table. This hook rewrites each
//! object–table manifold every step: from all hull vertices below the table or at most a band
//! above the lowest one (heights predicted one step ahead), it keeps the best-spread ones, one
//! per manifold slot.
//!
//! Constraints from rapier: a solver contact's `contact_id` indexes the manifold's points (warm
//! starting), so we can only fill as many slots as parry produced; the world uses a prediction
//! distance larger than the object, which makes parry always emit the whole (≤ 4 vertex)
//! feature. `SolverContact` has a private field, so new contacts are copies of existing ones.
//!
//! A face with more candidates than slots keeps a choice of them, and one that changes from step
//! to step can rock the body in a limit cycle that never comes to rest (README, "Why
//! never_settled trials never rest"). Tilt trials, which test a face resting on the table, so
//! give the hook more slots, a second table collider in the same plane adding a second manifold
//! (eight slots), and let it keep each body's contacts in their slots from step to step
//! ([`SupportContacts::holding`]). Drops keep the single table and the per-step choice: a tumbling
//! or rolling body must not be held on vertices it is rolling away from.
//!
//! Only the vertices near the table are looked at. The lowest predicted height is found by
//! descending the hull's edge graph from the vertex that was lowest at the body's last step, and
//! the candidates by a search over the graph that never leaves the band: on a convex polytope a
//! linear height has no local minimum but the global one, and every sublevel set is connected, so
//! this finds exactly the vertices a scan of the whole hull finds (see [`SupportContacts`]). A
//! smooth generated mesh has hundreds of hull vertices and touches the table with a few dozen.

use crate::hull::HullGraph;
use rapier3d::geometry::{ColliderHandle, SolverContact, NEW_CONTACT_BIT};
use rapier3d::math::{Pose, Vector};
use rapier3d::pipeline::{ContactModificationContext, PhysicsHooks};
use std::sync::Mutex;

/// rapier's contact hook that puts the object's contacts on the hull vertices of its support
/// polygon (see the module documentation).
///
/// The candidates are the vertices whose predicted height `h = z + min(v_z, 0)·dt` is at most
/// `max(lowest, 0) + band`. `h` is the smaller of two heights linear in the vertex (`z`, and
/// `z + v_z·dt`): each has its minimum at the end of a descent of the edge graph, and every
/// vertex at most `L` high in one of them is joined to that minimum by vertices at most `L` high
/// in it. The search therefore starts from both descents' ends and keeps every vertex up to the
/// band plus a slack (`SEARCH_SLACK` of the size) that covers rounding and the hull's own
/// flatness errors; among the vertices it reached, the lowest and the candidates are chosen by
/// the same arithmetic, in the same (index) order, as a scan of every vertex, so the contacts,
/// and the simulation, are the same bits.
pub struct SupportContacts {
    /// The table's collider: only its contacts (and those of `extra_tables`) are modified.
    pub table: ColliderHandle,
    /// More table colliders in the table's plane, each adding a manifold and so up to four
    /// slots; the object's contacts are shared out over all of them (see [`Self::holding`]).
    pub extra_tables: Vec<ColliderHandle>,
    /// Keep each body's contacts from step to step ([`hold`]) instead of choosing them afresh.
    pub keep_held: bool,
    /// Hull vertices in the collider's frame.
    pub hull: Vec<Vector>,
    /// The hull's edge graph, over the vertices of `hull`.
    pub graph: HullGraph,
    /// Vertices within this height of the lowest predicted one are contact candidates. It must
    /// be tiny (≈ 0.05 mm at 0.2 m): a wide band places contacts on vertices that are not
    /// touching, which props the object up on a lever and lets it slide.
    pub band: f32,
    /// How far past the band the search looks (metres): far above rounding, far below the band.
    pub slack: f32,
    /// The simulation's time step, s.
    pub dt: f32,
    /// Per body (by handle index): the vertex that was lowest at its last step, where the next
    /// descent starts. Only speed depends on it, never the result.
    hints: Mutex<Vec<u32>>,
    /// Per body (by handle index), with `keep_held`: the contacts it holds.
    held: Mutex<Vec<Held>>,
    scratch: Mutex<Scratch>,
}

/// A body's held contacts over all its table manifolds: the vertex in each slot (or [`EMPTY`]),
/// and the pose they were chosen at with the chosen (slot, world point) pairs. Every manifold
/// of one step sees the same pose: the first chooses, the others take their share.
#[derive(Debug, Clone)]
struct Held {
    slots: [u32; MAX_HELD],
    pose_bits: [u32; 7],
    chosen: Vec<(usize, Vector)>,
}

impl Default for Held {
    fn default() -> Self {
        Self {
            slots: [EMPTY; MAX_HELD],
            pose_bits: [u32::MAX; 7],
            chosen: Vec::new(),
        }
    }
}

// The scratch buffers and per-body hints are the search's working memory, not its state.
impl std::fmt::Debug for SupportContacts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SupportContacts")
            .field("table", &self.table)
            .field("extra_tables", &self.extra_tables)
            .field("keep_held", &self.keep_held)
            .field("hull_vertices", &self.hull.len())
            .field("band", &self.band)
            .field("slack", &self.slack)
            .field("dt", &self.dt)
            .finish_non_exhaustive()
    }
}

/// Reused buffers of the search: per vertex, the step at which it was evaluated and its
/// world position and predicted heights.
#[derive(Default)]
struct Scratch {
    stamp: Vec<u32>,
    /// The epoch at which a vertex joined the search.
    queued: Vec<u32>,
    epoch: u32,
    pos: Vec<Vector>,
    /// `z` and `z + v_z·dt`.
    heights: Vec<(f32, f32)>,
    queue: Vec<u32>,
    reached: Vec<u32>,
}

/// The search looks this fraction of the object's size beyond the band.
pub const SEARCH_SLACK: f64 = 1e-4;

impl SupportContacts {
    /// The hook for the table collider `table` and an object with these hull vertices (collider
    /// frame) and hull graph.
    pub fn new(
        table: ColliderHandle,
        hull: Vec<Vector>,
        graph: HullGraph,
        band: f32,
        slack: f32,
        dt: f32,
    ) -> Self {
        Self {
            table,
            extra_tables: Vec::new(),
            keep_held: false,
            hull,
            graph,
            band,
            slack,
            dt,
            hints: Mutex::new(Vec::new()),
            held: Mutex::new(Vec::new()),
            scratch: Mutex::new(Scratch::default()),
        }
    }

    /// The hook of a tilt trial: the object's contacts are shared out over the manifolds of
    /// `table` and `extra_tables` (colliders in the same plane) and each body keeps its contacts
    /// from step to step ([`hold`]).
    pub fn holding(mut self, extra_tables: Vec<ColliderHandle>) -> Self {
        self.extra_tables = extra_tables;
        self.keep_held = true;
        self
    }

    /// Which table collider `c` is: 0 for `table`, `k + 1` for `extra_tables[k]`.
    fn table_index(&self, c: ColliderHandle) -> Option<usize> {
        if c == self.table {
            Some(0)
        } else {
            self.extra_tables
                .iter()
                .position(|&t| t == c)
                .map(|k| k + 1)
        }
    }
}

/// parry emits at most four points per manifold, so a manifold has at most four slots.
const MAX_SLOTS: usize = 4;
/// The most slots a held body has over all its table manifolds.
const MAX_HELD: usize = 16;
/// An empty slot of [`Held`].
const EMPTY: u32 = u32::MAX;

impl Scratch {
    /// World position and the two predicted heights of vertex `i`, computed once per call.
    fn eval(
        &mut self,
        i: usize,
        hull: &[Vector],
        pose: &Pose,
        rb: &rapier3d::dynamics::RigidBody,
        dt: f32,
    ) -> (f32, f32) {
        if self.stamp[i] != self.epoch {
            let p = *pose * hull[i];
            let vz = rb.velocity_at_point(p).z;
            self.stamp[i] = self.epoch;
            self.pos[i] = p;
            self.heights[i] = (p.z, p.z + vz * dt);
        }
        self.heights[i]
    }
}

/// The predicted height the contact rule uses: `z + min(v_z, 0)·dt`, from the two heights.
fn predicted((z, zv): (f32, f32)) -> f32 {
    // z + min(vz, 0)·dt written as in the full scan: zv = z + vz·dt, and min(vz, 0)·dt = 0
    // exactly when vz ≥ 0, when zv ≥ z.
    if zv < z {
        zv
    } else {
        z
    }
}

impl PhysicsHooks for SupportContacts {
    fn modify_solver_contacts(&self, ctx: &mut ContactModificationContext) {
        let (object, body, object_is_first, table_j) =
            if let Some(j) = self.table_index(ctx.collider1) {
                (ctx.collider2, ctx.rigid_body2, false, j)
            } else if let Some(j) = self.table_index(ctx.collider2) {
                (ctx.collider1, ctx.rigid_body1, true, j)
            } else {
                return;
            };
        let (colliders, bodies) = (ctx.colliders, ctx.bodies);
        let Some(body) = body else {
            return;
        };
        let (Some(co), Some(rb)) = (colliders.get(object), bodies.get(body)) else {
            return;
        };
        let pose = *co.position();
        let Some(rigid) = ctx.rigid_mut() else {
            return;
        };
        let slots = rigid.manifold.points.len().min(MAX_SLOTS);
        if slots == 0 || rigid.solver_contacts.is_empty() || self.hull.is_empty() {
            return;
        }

        let n = self.hull.len();
        let body_index = body.into_raw_parts().0 as usize;
        let total = (slots * (1 + self.extra_tables.len())).min(MAX_HELD);
        let (t, r) = (pose.translation, pose.rotation);
        let pose_bits = [t.x, t.y, t.z, r.x, r.y, r.z, r.w].map(f32::to_bits);
        if self.keep_held {
            // Another manifold of this step already chose: take this manifold's share.
            let held = self.held.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(h) = held.get(body_index).filter(|h| h.pose_bits == pose_bits) {
                let share = share(&h.chosen, table_j, slots);
                drop(held);
                write_contacts(rigid, &share, object_is_first);
                return;
            }
        }
        let hint = {
            let hints = self.hints.lock().unwrap_or_else(|e| e.into_inner());
            hints.get(body_index).map_or(0, |&h| h as usize).min(n - 1)
        };
        let mut guard = self.scratch.lock().unwrap_or_else(|e| e.into_inner());
        let s = &mut *guard;
        if s.stamp.len() != n {
            s.stamp = vec![0; n];
            s.queued = vec![0; n];
            s.pos = vec![Vector::ZERO; n];
            s.heights = vec![(0.0, 0.0); n];
            s.epoch = 0;
        }
        s.epoch = s.epoch.wrapping_add(1);
        if s.epoch == 0 {
            s.stamp.fill(0);
            s.queued.fill(0);
            s.epoch = 1;
        }
        let graph_usable = self.graph.len() == n;
        let (hull, dt) = (&self.hull[..], self.dt);

        s.reached.clear();
        if graph_usable {
            // Descend each of the two linear heights from the hint.
            let mut seeds = [hint, hint];
            for (k, seed) in seeds.iter_mut().enumerate() {
                let key = |h: (f32, f32)| if k == 0 { h.0 } else { h.1 };
                let mut v = hint;
                let mut hv = key(s.eval(v, hull, &pose, rb, dt));
                loop {
                    let mut next = None;
                    for &w in self.graph.neighbours(v) {
                        let hw = key(s.eval(w as usize, hull, &pose, rb, dt));
                        if hw < hv {
                            hv = hw;
                            next = Some(w as usize);
                        }
                    }
                    match next {
                        Some(w) => v = w,
                        None => break,
                    }
                }
                *seed = v;
            }
            let found = seeds
                .iter()
                .map(|&v| predicted(s.heights[v]))
                .fold(f32::INFINITY, f32::min);
            let level = found.max(0.0) + self.band + self.slack;
            // Breadth-first over the vertices at most `level` high.
            s.queue.clear();
            let epoch = s.epoch;
            for &v in &seeds {
                if predicted(s.heights[v]) <= level && s.queued[v] != epoch {
                    s.queued[v] = epoch;
                    s.queue.push(v as u32);
                }
            }
            for &v in self.graph.isolated() {
                if s.queued[v as usize] != epoch {
                    s.queued[v as usize] = epoch;
                    s.eval(v as usize, hull, &pose, rb, dt);
                    s.reached.push(v);
                }
            }
            let mut head = 0;
            while head < s.queue.len() {
                let v = s.queue[head] as usize;
                head += 1;
                s.reached.push(v as u32);
                for &w in self.graph.neighbours(v) {
                    if s.queued[w as usize] == epoch {
                        continue;
                    }
                    let hw = predicted(s.eval(w as usize, hull, &pose, rb, dt));
                    if hw <= level {
                        s.queued[w as usize] = epoch;
                        s.queue.push(w);
                    }
                }
            }
            s.reached.sort_unstable();
        } else {
            for i in 0..n {
                s.eval(i, hull, &pose, rb, dt);
                s.reached.push(i as u32);
            }
        }

        let lowest = s
            .reached
            .iter()
            .map(|&i| predicted(s.heights[i as usize]))
            .fold(f32::INFINITY, f32::min);
        // Every penetrating vertex is a candidate, so a face that sank a little under the
        // solver's slop is held by all its corners, not by whichever one is deepest.
        let limit = lowest.max(0.0) + self.band;
        let cand: Vec<usize> = s
            .reached
            .iter()
            .map(|&i| i as usize)
            .filter(|&i| predicted(s.heights[i]) <= limit)
            .collect();
        if let Some(&low) = s
            .reached
            .iter()
            .find(|&&i| predicted(s.heights[i as usize]) == lowest)
        {
            let mut hints = self.hints.lock().unwrap_or_else(|e| e.into_inner());
            if hints.len() <= body_index {
                hints.resize(body_index + 1, 0);
            }
            hints[body_index] = low;
        }
        let chosen: Vec<(usize, Vector)> = if self.keep_held {
            let mut held = self.held.lock().unwrap_or_else(|e| e.into_inner());
            if held.len() <= body_index {
                held.resize(body_index + 1, Held::default());
            }
            let h = &mut held[body_index];
            let c = hold(&s.pos, &s.heights, &cand, &h.slots[..total], self.band);
            h.slots = [EMPTY; MAX_HELD];
            for &(k, v) in &c {
                h.slots[k] = v as u32;
            }
            h.pose_bits = pose_bits;
            h.chosen = c.iter().map(|&(k, v)| (k, s.pos[v])).collect();
            share(&h.chosen, table_j, slots)
        } else {
            spread(&s.pos, &cand, slots)
                .into_iter()
                .enumerate()
                .map(|(k, v)| (k, s.pos[v]))
                .collect()
        };
        drop(guard);
        write_contacts(rigid, &chosen, object_is_first);
    }
}

/// Manifold `j`'s share of a body's chosen (slot, point) pairs over all its manifolds of
/// `slots` slots each, renumbered to the manifold's own slots.
fn share(chosen: &[(usize, Vector)], j: usize, slots: usize) -> Vec<(usize, Vector)> {
    let (lo, hi) = (j * slots, (j + 1) * slots);
    chosen
        .iter()
        .filter(|&&(k, _)| k >= lo && k < hi)
        .map(|&(k, p)| (k - lo, p))
        .collect()
}

/// Replaces the manifold's solver contacts with one per (slot, world point) pair, each on the
/// table straight below its point.
fn write_contacts(
    rigid: &mut rapier3d::pipeline::ModifiableManifold<'_>,
    chosen: &[(usize, Vector)],
    object_is_first: bool,
) {
    {
        let template = rigid.solver_contacts[0];
        let old: Vec<SolverContact> = std::mem::take(rigid.solver_contacts);
        for &(slot, p) in chosen {
            let on_table = Vector::new(p.x, p.y, 0.0);
            let mut sc = old
                .iter()
                .find(|c| (c.contact_id[0] & !NEW_CONTACT_BIT) as usize == slot)
                .copied()
                .unwrap_or_else(|| {
                    let mut c = template;
                    c.contact_id = [slot as u32 | NEW_CONTACT_BIT];
                    c
                });
            if object_is_first {
                sc.anchor1 = p;
                sc.anchor2 = on_table;
            } else {
                sc.anchor1 = on_table;
                sc.anchor2 = p;
            }
            sc.dist = p.z;
            sc.tangent_velocity = Vector::ZERO;
            rigid.solver_contacts.push(sc);
        }
        *rigid.normal = if object_is_first {
            -Vector::Z
        } else {
            Vector::Z
        };
    }
}

/// The contacts of a body that held `held` (a vertex or [`EMPTY`] per slot, over all its
/// manifolds) at its last step, as (slot, vertex).
///
/// With nothing held (the first step), [`spread`] picks the first four and the farthest-point
/// rule below the rest. Afterwards a held vertex keeps its slot while it is a candidate and not
/// lifting off (above the table and rising more than a tenth of the band in the step). The
/// deepest candidate not held takes a free slot, or, once it is twice the band deeper than every
/// held vertex (a corner sinking without support), the slot of the held vertex nearest to it.
/// Free slots then go, one by one, to the candidate farthest from those chosen.
fn hold(
    pos: &[Vector],
    heights: &[(f32, f32)],
    cand: &[usize],
    held: &[u32],
    band: f32,
) -> Vec<(usize, usize)> {
    let slots = held.len();
    let fresh = held.iter().all(|&v| v == EMPTY);
    let lifting = |i: usize| heights[i].0 > 0.0 && heights[i].1 > heights[i].0 + 0.1 * band;
    let xy = |i: usize, j: usize| (pos[i].x - pos[j].x).hypot(pos[i].y - pos[j].y);
    let mut out: Vec<Option<usize>> = if fresh {
        let mut o: Vec<Option<usize>> = spread(pos, cand, slots.min(MAX_SLOTS))
            .into_iter()
            .map(Some)
            .collect();
        o.resize(slots, None);
        o
    } else {
        held.iter()
            .map(|&v| {
                let v = v as usize;
                (v != EMPTY as usize && cand.contains(&v) && !lifting(v)).then_some(v)
            })
            .collect()
    };
    if !fresh {
        let deepest = cand
            .iter()
            .copied()
            .filter(|v| !out.contains(&Some(*v)))
            .min_by(|a, b| {
                predicted(heights[*a])
                    .total_cmp(&predicted(heights[*b]))
                    .then(a.cmp(b))
            });
        let held_lowest = out
            .iter()
            .flatten()
            .map(|&v| predicted(heights[v]))
            .fold(f32::INFINITY, f32::min);
        if let Some(d) = deepest {
            if let Some(free) = out.iter().position(Option::is_none) {
                out[free] = Some(d);
            } else if predicted(heights[d]) < held_lowest - 2.0 * band {
                let nearest = (0..slots)
                    .min_by(|&a, &b| {
                        let (va, vb) = (out[a].unwrap_or(d), out[b].unwrap_or(d));
                        xy(va, d).total_cmp(&xy(vb, d)).then(a.cmp(&b))
                    })
                    .unwrap_or(0);
                out[nearest] = Some(d);
            }
        }
    }
    while let Some(free) = out.iter().position(Option::is_none) {
        let chosen: Vec<usize> = out.iter().flatten().copied().collect();
        let rest: Vec<usize> = cand
            .iter()
            .copied()
            .filter(|i| !chosen.contains(i))
            .collect();
        if rest.is_empty() {
            break;
        }
        let best = argmax(&rest, |i| {
            chosen
                .iter()
                .map(|&c| xy(i, c))
                .fold(f32::INFINITY, f32::min)
        });
        out[free] = Some(best);
    }
    out.into_iter()
        .enumerate()
        .filter_map(|(k, v)| v.map(|v| (k, v)))
        .collect()
}

/// Up to `k` candidates that spread the contact patch: the one farthest from the candidates'
/// centroid, the one farthest from it, the one farthest from that line, and the one farthest on
/// the other side. The choice depends only on where the candidates are, not on which is deepest,
/// and near-ties go to the lowest vertex index: a resting face then keeps the same contacts
/// from step to step, where re-picking among equally low vertices would make it vibrate.
///
/// Known defect (README, "Why never_settled trials never rest"): the choice ignores depth, so
/// when a sunken face's candidate set changes, the spread can leave out the deepest vertex, the
/// one carrying the load, and the body rocks in a limit cycle that never comes to rest.
fn spread(world: &[Vector], cand: &[usize], k: usize) -> Vec<usize> {
    if cand.len() <= k {
        return cand.to_vec();
    }
    let xy = |i: usize| (world[i].x, world[i].y);
    let n = cand.len() as f32;
    let (cx, cy) = cand.iter().fold((0.0, 0.0), |(sx, sy), &i| {
        let (x, y) = xy(i);
        (sx + x / n, sy + y / n)
    });
    let a = argmax(cand, |i| {
        let (x, y) = xy(i);
        (x - cx).hypot(y - cy)
    });
    let (ax, ay) = xy(a);
    let b = argmax(cand, |i| {
        let (x, y) = xy(i);
        (x - ax).hypot(y - ay)
    });
    let mut out = vec![a, b];
    let (bx, by) = xy(b);
    let len = (bx - ax).hypot(by - ay).max(f32::MIN_POSITIVE);
    let side = |i: usize| {
        let (x, y) = xy(i);
        ((bx - ax) * (y - ay) - (by - ay) * (x - ax)) / len
    };
    if k >= 3 {
        let c = argmax(cand, |i| side(i).abs());
        let sign = side(c).signum();
        out.push(c);
        if k >= 4 {
            let d = argmax(cand, |i| -sign * side(i));
            if -sign * side(d) > 0.0 {
                out.push(d);
            }
        }
    }
    out.truncate(k);
    out.sort_unstable();
    out.dedup();
    out
}

/// The lowest-index candidate whose value is within a relative 1e-4 of the maximum.
fn argmax(cand: &[usize], f: impl Fn(usize) -> f32) -> usize {
    let best = cand.iter().map(|&i| f(i)).fold(f32::NEG_INFINITY, f32::max);
    let tol = best.abs() * 1e-4;
    cand.iter()
        .copied()
        .filter(|&i| f(i) >= best - tol)
        .min()
        .unwrap_or(cand[0])
}
