//! uop-synth: deterministic procedural meshes, the default dataset and the test fixtures.
//!
//! Every generated part is a closed, consistently wound (outward normals, positive volume)
//! triangle surface without duplicate vertices; compound objects (mug, table, chair, capped
//! bottle) are several such parts that may touch or overlap, as convex decompositions do.
//! Meshes are axis-aligned exactly as built: no random rotation, because the labeller's tests
//! rely on known orientations.
//!
//! Placement conventions: the primitives (`box_mesh`, `prism`, `cone`, `uv_sphere`,
//! `superquadric`, `torus`, `l_block`, `convex_polytope*`) are centred on their bounding box
//! at the origin; `hemisphere` has its flat face on z = 0; everyday objects (bowl, mug,
//! bottle, table, chair) stand on z = 0 centred on the z axis. Units are metres.
//!
//! Besides the default dataset ([`generate`], [`write_dataset`]), [`Category`] lists the 22
//! object categories of Upright-Net's scheme used by the UOP paper's Table III, with a
//! generator of real-world size for each ([`sample_category`]) and a writer for the
//! train/eval split ([`write_category_split`]).

mod buildings;
mod catalog;
mod category;
#[cfg(test)]
mod category_tests;
mod check;
mod containers;
mod devices;
mod export;
mod furniture;
mod headwear;
mod hull;
mod lighting;
mod parts;
mod primitives;
mod shapes;
mod split;
#[cfg(test)]
mod tests;
mod vehicles;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use uop_geometry::mesh::Mesh;

pub use category::{sample_category, Category, Group};
pub use check::{check_closed, NotClosed, PartDefect, PartStats};
pub use export::{write_dataset, write_obj};
pub use hull::{convex_hull, convex_polytope, convex_polytope_fit};
pub use primitives::{box_mesh, cone, hemisphere, l_block, prism, superquadric, torus, uv_sphere};
pub use shapes::{
    bottle, bowl, chair, mug, table, table_with_inset, BottleParams, BowlParams, ChairParams,
    MugParams,
};
pub use split::{
    category_object, category_rng, table_iii_counts, write_category_split, write_split,
    CategoryCount, CategorySplit, Split, SplitError, SplitObject, EVAL_PER_CATEGORY,
    SPLIT_MANIFEST, TRAIN_PER_CATEGORY,
};

/// The families of generated objects.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum ShapeKind {
    /// A rectangular box: six stable faces.
    Box,
    /// A right prism on a regular polygon.
    Prism,
    /// A circular cylinder: two stable caps, rolls on its side.
    Cylinder,
    /// A circular cone: stable on its base only.
    Cone,
    /// A sphere: no stable plane.
    Sphere,
    /// A half sphere: stable on its flat face.
    Hemisphere,
    /// An open bowl with a wall thickness.
    Bowl,
    /// A cup with a handle.
    Mug,
    /// A bottle: body, shoulder and neck.
    Bottle,
    /// A table top on legs.
    Table,
    /// A chair: seat, legs and a back.
    Chair,
    /// An L-shaped block.
    LBlock,
    /// A torus (ring).
    Torus,
    /// The convex hull of random points.
    ConvexPolytope,
    /// A superquadric (rounded box to star-like shape, by its exponents).
    Superquadric,
}

impl ShapeKind {
    /// Every kind, in the order the generator cycles through them.
    pub const ALL: [ShapeKind; 15] = [
        ShapeKind::Box,
        ShapeKind::Prism,
        ShapeKind::Cylinder,
        ShapeKind::Cone,
        ShapeKind::Sphere,
        ShapeKind::Hemisphere,
        ShapeKind::Bowl,
        ShapeKind::Mug,
        ShapeKind::Bottle,
        ShapeKind::Table,
        ShapeKind::Chair,
        ShapeKind::LBlock,
        ShapeKind::Torus,
        ShapeKind::ConvexPolytope,
        ShapeKind::Superquadric,
    ];

    /// The snake_case name, identical to the serde representation.
    pub fn name(&self) -> &'static str {
        match self {
            ShapeKind::Box => "box",
            ShapeKind::Prism => "prism",
            ShapeKind::Cylinder => "cylinder",
            ShapeKind::Cone => "cone",
            ShapeKind::Sphere => "sphere",
            ShapeKind::Hemisphere => "hemisphere",
            ShapeKind::Bowl => "bowl",
            ShapeKind::Mug => "mug",
            ShapeKind::Bottle => "bottle",
            ShapeKind::Table => "table",
            ShapeKind::Chair => "chair",
            ShapeKind::LBlock => "l_block",
            ShapeKind::Torus => "torus",
            ShapeKind::ConvexPolytope => "convex_polytope",
            ShapeKind::Superquadric => "superquadric",
        }
    }

    /// Inverse of [`ShapeKind::name`].
    pub fn from_name(name: &str) -> Option<ShapeKind> {
        ShapeKind::ALL.into_iter().find(|k| k.name() == name)
    }
}

impl std::fmt::Display for ShapeKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One object of a generated stream.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthObject {
    /// `{index:06}_{kind}`, e.g. `000042_mug`.
    pub name: String,
    /// Its family.
    pub kind: ShapeKind,
    /// The triangle mesh, metres.
    pub mesh: Mesh,
    /// The dimensions actually used (metres, counts, exponents), as a JSON object.
    pub params: serde_json::Value,
}

// Distinct from the per-object stream so that the kind schedule and the dimensions never
// consume each other's randomness.
const KIND_SCHEDULE_SALT: u64 = 0x9E37_79B9_7F4A_7C15;

/// The kind of object `index` in the stream for `seed`.
///
/// Indices are grouped in blocks of 15 and each block is a seeded permutation of
/// [`ShapeKind::ALL`]: every 15 consecutive aligned objects cover every kind, yet the order
/// still varies between blocks and seeds.
pub fn kind_for(seed: u64, index: u64) -> ShapeKind {
    let n = ShapeKind::ALL.len() as u64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ KIND_SCHEDULE_SALT);
    rng.set_stream(index / n);
    let mut order = ShapeKind::ALL;
    // Own Fisher-Yates on raw u64s: its output is fixed by ChaCha alone, not by how a rand
    // release happens to implement shuffling.
    for i in (1..order.len()).rev() {
        let j = (rand::RngCore::next_u64(&mut rng) % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
    order[(index % n) as usize]
}

/// The random stream that sizes object `index` of `seed`.
pub fn object_rng(seed: u64, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    rng
}

/// Object `index` of the stream for `seed`; depends on nothing but `(seed, index)`.
pub fn generate(seed: u64, index: u64) -> SynthObject {
    let kind = kind_for(seed, index);
    let mut rng = object_rng(seed, index);
    let (mesh, params) = catalog::sample(kind, &mut rng);
    SynthObject {
        name: format!("{index:06}_{}", kind.name()),
        kind,
        mesh,
        params,
    }
}

/// A specific kind with random dimensions from the given rng.
pub fn generate_kind(kind: ShapeKind, rng: &mut ChaCha8Rng) -> Mesh {
    catalog::sample(kind, rng).0
}
