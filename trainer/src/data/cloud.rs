//! One training example: a labelled partial point cloud.

/// Points with their labels, in the object frame until normalised.
#[derive(Debug, Clone, PartialEq)]
pub struct Cloud {
    /// Point coordinates.
    pub points: Vec<[f32; 3]>,
    /// Whether each point is a support point of some stable plane.
    pub stable: Vec<bool>,
    /// Stable-plane index per point, −1 for none.
    pub instance: Vec<i32>,
}

impl Cloud {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The points at `idx`, in that order.
    pub fn pick(&self, idx: &[usize]) -> Cloud {
        Cloud {
            points: idx.iter().map(|&i| self.points[i]).collect(),
            stable: idx.iter().map(|&i| self.stable[i]).collect(),
            instance: idx.iter().map(|&i| self.instance[i]).collect(),
        }
    }
}

/// An object's data in memory: its stored views, its labelled surface (for synthesised views)
/// and the outward normals of its planes (index = instance label).
#[derive(Debug, Clone)]
pub struct ObjectData {
    /// The annotation's object id.
    pub object_id: String,
    /// The partial views stored in the shard.
    pub views: Vec<Cloud>,
    /// The whole labelled surface cloud.
    pub surface: Cloud,
    /// Outward surface normals of `surface`, one per point (may be empty).
    pub surface_normals: Vec<[f32; 3]>,
    /// Outward normals of the stable planes, indexed by instance label.
    pub plane_normals: Vec<[f64; 3]>,
}
