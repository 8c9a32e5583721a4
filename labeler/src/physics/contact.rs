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

use rapier3d::geometry::{ColliderHandle, SolverContact, NEW_CONTACT_BIT};
use rapier3d::math::Vector;
use rapier3d::pipeline::{ContactModificationContext, PhysicsHooks};

/// rapier's contact hook that puts the object's contacts on the hull vertices of its support
/// polygon (see the module documentation).
pub struct SupportContacts {
    /// The table's collider: only its contacts are modified.
    pub table: ColliderHandle,
    /// Hull vertices in the collider's frame.
    pub hull: Vec<Vector>,
    /// Vertices within this height of the lowest predicted one are contact candidates. It must
    /// be tiny (≈ 0.05 mm at 0.2 m): a wide band places contacts on vertices that are not
    /// touching, which props the object up on a lever and lets it slide.
    pub band: f32,
    /// The simulation's time step, s.
    pub dt: f32,
}

const MAX_SLOTS: usize = 4;

impl PhysicsHooks for SupportContacts {
    fn modify_solver_contacts(&self, ctx: &mut ContactModificationContext) {
        let (object, body, object_is_first) = if ctx.collider1 == self.table {
            (ctx.collider2, ctx.rigid_body2, false)
        } else if ctx.collider2 == self.table {
            (ctx.collider1, ctx.rigid_body1, true)
        } else {
            return;
        };
        let (colliders, bodies) = (ctx.colliders, ctx.bodies);
        let (Some(co), Some(rb)) = (colliders.get(object), body.and_then(|b| bodies.get(b))) else {
            return;
        };
        let pose = *co.position();
        let Some(rigid) = ctx.rigid_mut() else {
            return;
        };
        let slots = rigid.manifold.points.len().min(MAX_SLOTS);
        if slots == 0 || rigid.solver_contacts.is_empty() {
            return;
        }

        // Predicted heights one step ahead, so a vertex about to hit the table is caught now.
        let mut lowest = f32::INFINITY;
        let mut world: Vec<(Vector, f32)> = Vec::with_capacity(self.hull.len());
        for v in &self.hull {
            let p = pose * *v;
            let vz = rb.velocity_at_point(p).z;
            let h = p.z + vz.min(0.0) * self.dt;
            lowest = lowest.min(h);
            world.push((p, h));
        }
        // Every penetrating vertex is a candidate, so a face that sank a little under the
        // solver's slop is held by all its corners, not by whichever one is deepest.
        let limit = lowest.max(0.0) + self.band;
        let cand: Vec<usize> = (0..world.len()).filter(|&i| world[i].1 <= limit).collect();
        let chosen = spread(&world, &cand, slots);

        let template = rigid.solver_contacts[0];
        let old: Vec<SolverContact> = std::mem::take(rigid.solver_contacts);
        for (slot, &vi) in chosen.iter().enumerate() {
            let p = world[vi].0;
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

/// Up to `k` candidates that spread the contact patch: the one farthest from the candidates'
/// centroid, the one farthest from it, the one farthest from that line, and the one farthest on
/// the other side. The choice depends only on where the candidates are, not on which is deepest,
/// and near-ties go to the lowest vertex index: a resting face then keeps the same contacts
/// from step to step, where re-picking among equally low vertices would make it vibrate.
fn spread(world: &[(Vector, f32)], cand: &[usize], k: usize) -> Vec<usize> {
    if cand.len() <= k {
        return cand.to_vec();
    }
    let xy = |i: usize| (world[i].0.x, world[i].0.y);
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
