//! Object categories of Upright-Net's scheme (the UOP paper's Table III): 15 seen and 7 unseen
//! categories, each with a random generator of real-world size.
//!
//! Bottle, bowl, chair, mug and table reuse the default dataset's kind generators unchanged
//! (same code path, same draws); the other 17 are built here from closed parts and settled
//! onto z = 0 with their bounding box centred on the z axis. Every new generator records its
//! sub-style under `"style"` in the params, beside the dimensions it used.

use super::catalog::{self, int};
use super::ShapeKind;
use super::{buildings, containers, devices, furniture, headwear, lighting, vehicles};
use rand::RngCore;
use serde_json::Value;
use uop_geometry::mesh::Mesh;

/// A category of Upright-Net's scheme.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Category {
    /// A bed: frame, mattress, headboard.
    Bed,
    /// A bench: a seat slab on legs or solid ends.
    Bench,
    /// A bottle (the default dataset's bottle).
    Bottle,
    /// A bowl (the default dataset's bowl).
    Bowl,
    /// A bus on four or six wheels.
    Bus,
    /// A cabinet: a box body with doors, drawers or shelves.
    Cabinet,
    /// A camera: a body with a lens.
    Camera,
    /// A cap or hat: a crown with a brim.
    Cap,
    /// A car on four wheels.
    Car,
    /// A chair (the default dataset's chair).
    Chair,
    /// A jar: a body with a neck and a lid.
    Jar,
    /// A laptop opened at an angle.
    Laptop,
    /// A mug (the default dataset's mug).
    Mug,
    /// A printer with its paper trays.
    Printer,
    /// A table (the default dataset's table).
    Table,
    /// A basket: an open container, maybe with handles.
    Basket,
    /// A helicopter on skids.
    Helicopter,
    /// A desk or floor lamp.
    Lamp,
    /// A cooking pot or a flower pot.
    Pot,
    /// A skateboard on four wheels.
    Skateboard,
    /// A sofa.
    Sofa,
    /// A tower: stacked sections on a wider base.
    Tower,
}

/// Whether a category is among those a model trains on (seen) or only evaluated on.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// Trained and evaluated on.
    Seen,
    /// Evaluated on only.
    Unseen,
}

impl Category {
    /// The 15 seen categories, in the paper's order.
    pub const SEEN: [Category; 15] = [
        Category::Bed,
        Category::Bench,
        Category::Bottle,
        Category::Bowl,
        Category::Bus,
        Category::Cabinet,
        Category::Camera,
        Category::Cap,
        Category::Car,
        Category::Chair,
        Category::Jar,
        Category::Laptop,
        Category::Mug,
        Category::Printer,
        Category::Table,
    ];

    /// The 7 unseen categories, in the paper's order.
    pub const UNSEEN: [Category; 7] = [
        Category::Basket,
        Category::Helicopter,
        Category::Lamp,
        Category::Pot,
        Category::Skateboard,
        Category::Sofa,
        Category::Tower,
    ];

    /// All 22 categories: the seen ones, then the unseen ones.
    pub const ALL: [Category; 22] = {
        let mut all = [Category::Bed; 22];
        let mut i = 0;
        while i < Self::SEEN.len() {
            all[i] = Self::SEEN[i];
            i += 1;
        }
        while i < all.len() {
            all[i] = Self::UNSEEN[i - Self::SEEN.len()];
            i += 1;
        }
        all
    };

    /// The snake_case name, identical to the serde representation.
    pub fn name(&self) -> &'static str {
        match self {
            Category::Bed => "bed",
            Category::Bench => "bench",
            Category::Bottle => "bottle",
            Category::Bowl => "bowl",
            Category::Bus => "bus",
            Category::Cabinet => "cabinet",
            Category::Camera => "camera",
            Category::Cap => "cap",
            Category::Car => "car",
            Category::Chair => "chair",
            Category::Jar => "jar",
            Category::Laptop => "laptop",
            Category::Mug => "mug",
            Category::Printer => "printer",
            Category::Table => "table",
            Category::Basket => "basket",
            Category::Helicopter => "helicopter",
            Category::Lamp => "lamp",
            Category::Pot => "pot",
            Category::Skateboard => "skateboard",
            Category::Sofa => "sofa",
            Category::Tower => "tower",
        }
    }

    /// Inverse of [`Category::name`].
    pub fn from_name(name: &str) -> Option<Category> {
        Category::ALL.into_iter().find(|c| c.name() == name)
    }

    /// Seen or unseen.
    pub fn group(&self) -> Group {
        if Category::SEEN.contains(self) {
            Group::Seen
        } else {
            Group::Unseen
        }
    }

    /// The default dataset's kind this category reuses, if any.
    pub fn shape_kind(&self) -> Option<ShapeKind> {
        match self {
            Category::Bottle => Some(ShapeKind::Bottle),
            Category::Bowl => Some(ShapeKind::Bowl),
            Category::Chair => Some(ShapeKind::Chair),
            Category::Mug => Some(ShapeKind::Mug),
            Category::Table => Some(ShapeKind::Table),
            _ => None,
        }
    }
}

impl std::fmt::Display for Category {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::fmt::Display for Group {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Group::Seen => "seen",
            Group::Unseen => "unseen",
        })
    }
}

/// A random object of `category` from `rng`: the mesh (metres, standing on z = 0 in its
/// natural upright pose) and the params it was built from (a JSON object; the new
/// categories record their sub-style under `"style"`).
///
/// Bottle, bowl, chair, mug and table are exactly the default dataset's kinds of the same
/// name, drawn the same way.
pub fn sample_category<R: RngCore + ?Sized>(category: Category, rng: &mut R) -> (Mesh, Value) {
    match category {
        Category::Bottle => catalog::sample(ShapeKind::Bottle, rng),
        Category::Bowl => catalog::sample(ShapeKind::Bowl, rng),
        Category::Chair => catalog::sample(ShapeKind::Chair, rng),
        Category::Mug => catalog::sample(ShapeKind::Mug, rng),
        Category::Table => catalog::sample(ShapeKind::Table, rng),
        Category::Bed => furniture::bed(rng),
        Category::Bench => furniture::bench(rng),
        Category::Cabinet => furniture::cabinet(rng),
        Category::Sofa => furniture::sofa(rng),
        Category::Bus => vehicles::bus(rng),
        Category::Car => vehicles::car(rng),
        Category::Helicopter => vehicles::helicopter(rng),
        Category::Skateboard => vehicles::skateboard(rng),
        Category::Camera => devices::camera(rng),
        Category::Laptop => devices::laptop(rng),
        Category::Printer => devices::printer(rng),
        Category::Basket => containers::basket(rng),
        Category::Jar => containers::jar(rng),
        Category::Pot => containers::pot(rng),
        Category::Cap => headwear::cap(rng),
        Category::Lamp => lighting::lamp(rng),
        Category::Tower => buildings::tower(rng),
    }
}

/// One of `styles`, uniformly.
pub(crate) fn pick<R: RngCore + ?Sized>(rng: &mut R, styles: &[&'static str]) -> &'static str {
    styles[int(rng, 0, styles.len() - 1)]
}
