//! One training example: a labelled partial point cloud.

/// Points with their labels, in the object frame until normalised.
#[derive(Debug, Clone, PartialEq)]
pub struct Cloud {
    pub points: Vec<[f32; 3]>,
    pub stable: Vec<bool>,
    /// Stable-plane index per point, −1 for none.
    pub instance: Vec<i32>,
}

impl Cloud {
    pub fn len(&self) -> usize {
        self.points.len()
    }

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
    pub object_id: String,
    pub views: Vec<Cloud>,
    pub surface: Cloud,
    /// Outward surface normals of `surface`, one per point (may be empty).
    pub surface_normals: Vec<[f32; 3]>,
    pub plane_normals: Vec<[f64; 3]>,
}
