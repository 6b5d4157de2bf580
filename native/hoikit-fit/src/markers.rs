//! Markers on the body: the layout's [`MarkerSpec`] (defined with the layout format, `layout.rs`)
//! and the solved [`Placement`] of each marker on the surface.
use hoikit_core::BodyModel;

pub use crate::layout::MarkerSpec;
use crate::{invalid, FitError};

/// Farther than this off the skin is a unit mistake (mm written as m).
const MAX_OFFSET_M: f64 = 0.1;

/// Where a marker sits: a point of face `face` by barycentric weights over its corners
/// `vertices` (or a vertex alone: `face` None, weights [1, 0, 0]), pushed `offset_m` along the
/// interpolated vertex normal: rest position Σ bᵢ (vᵢ + offset·nᵢ).
#[derive(Clone, Debug, PartialEq)]
pub struct Placement {
    pub face: Option<u32>,
    pub vertices: [u32; 3],
    pub bary: [f64; 3],
    pub offset_m: f64,
    /// The layout's rigid segment this marker is a landmark of (see `MarkerSpec::segment`).
    pub segment: Option<u16>,
    /// A free marker (see `MarkerSpec::free`): only the weak placement prior holds it.
    pub free: bool,
}

impl Placement {
    pub fn from_spec(spec: &MarkerSpec, model: &BodyModel) -> Result<Self, FitError> {
        let (nv, nf) = (model.num_vertices(), model.faces.len());
        let bad = |m: String| invalid(format!("marker '{}': {m}", spec.label));
        let off = spec.offset_m as f64;
        if !off.is_finite() || off.abs() > MAX_OFFSET_M {
            return bad(format!("offset {off} m is not a skin offset (|offset| ≤ {MAX_OFFSET_M} m)"));
        }
        if let Some((f, b)) = spec.face {
            if f as usize >= nf {
                return bad(format!("face {f} is past the model's {nf} faces"));
            }
            let b = b.map(|x| x as f64);
            let sum: f64 = b.iter().sum();
            if b.iter().any(|x| !x.is_finite() || *x < -1e-3) || (sum - 1.0).abs() > 1e-3 {
                return bad(format!("barycentric weights {b:?} must be ≥ 0 and sum to 1"));
            }
            return Ok(Placement {
                face: Some(f),
                vertices: model.faces[f as usize],
                bary: b.map(|x| x / sum),
                offset_m: off,
                segment: spec.segment,
                free: spec.free,
            });
        }
        if spec.vertex as usize >= nv {
            return bad(format!("vertex {} is past the model's {nv} vertices", spec.vertex));
        }
        let v = spec.vertex;
        Ok(Placement { face: None, vertices: [v, v, v], bary: [1.0, 0.0, 0.0], offset_m: off, segment: spec.segment, free: spec.free })
    }

    /// The rest position of the placement on a mesh's corners `x` (each pushed along its normal).
    pub fn on_corners(&self, x: &[glam::DVec3; 3]) -> glam::DVec3 {
        x[0] * self.bary[0] + x[1] * self.bary[1] + x[2] * self.bary[2]
    }

    /// The corner with the largest weight.
    pub fn vertex(&self) -> u32 {
        let k = (0..3).max_by(|&a, &b| self.bary[a].total_cmp(&self.bary[b])).unwrap_or(0);
        self.vertices[k]
    }

    /// The same point as a face placement (a vertex gets one of its faces, weight 1 there).
    pub fn on_face(&self, surface: &crate::surface::Surface) -> Self {
        if self.face.is_some() {
            return self.clone();
        }
        let v = self.vertices[0];
        let Some(&f) = surface.faces_of(v).first() else { return self.clone() };
        let tri = surface.faces[f as usize];
        let bary = tri.map(|u| if u == v { 1.0 } else { 0.0 });
        Placement { face: Some(f), vertices: tri, bary, ..self.clone() }
    }
}

/// The marker indices of each layout segment (in the order of the segments' numbers).
pub fn segment_groups(placements: &[Placement]) -> Vec<Vec<usize>> {
    let mut ids: Vec<u16> = placements.iter().filter_map(|p| p.segment).collect();
    ids.sort_unstable();
    ids.dedup();
    ids.iter().map(|&s| (0..placements.len()).filter(|&m| placements[m].segment == Some(s)).collect()).collect()
}
