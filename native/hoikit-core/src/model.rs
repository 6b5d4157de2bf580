//! A generic linear-blend-skinning body model (SMPL-X, MANO, the open body), in model coordinates:
//! metres, Y up, facing +Z. Dense arrays are row-major `f32`.
use crate::error::{ModelError, Result};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelKind {
    SmplX,
    Mano,
    Open,
    Generic,
}

impl ModelKind {
    pub fn as_str(self) -> &'static str {
        match self {
            ModelKind::SmplX => "smplx",
            ModelKind::Mano => "mano",
            ModelKind::Open => "open",
            ModelKind::Generic => "generic",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "smplx" => ModelKind::SmplX,
            "mano" => ModelKind::Mano,
            "open" => ModelKind::Open,
            "generic" => ModelKind::Generic,
            _ => return None,
        })
    }
}

/// Hand PCA basis (rows are components, 45 = 15 joints × axis-angle) and mean pose.
#[derive(Debug, Clone)]
pub struct HandPca {
    pub components: Vec<f32>, // 45 × 45
    pub mean: Vec<f32>,       // 45
}

/// Sparse skinning weights: per vertex, up to `MAX_INFLUENCES` (joint, weight) pairs.
#[derive(Debug, Clone, Default)]
pub struct SparseWeights {
    pub offsets: Vec<u32>, // V + 1
    pub joints: Vec<u32>,
    pub weights: Vec<f32>,
}

impl SparseWeights {
    /// From a dense V×J matrix, keeping exact non-zeros (no truncation: results stay exact).
    pub fn from_dense(dense: &[f32], v: usize, j: usize) -> Self {
        let mut s = SparseWeights { offsets: Vec::with_capacity(v + 1), ..Default::default() };
        s.offsets.push(0);
        for row in dense.chunks_exact(j).take(v) {
            for (ji, &w) in row.iter().enumerate() {
                if w != 0.0 {
                    s.joints.push(ji as u32);
                    s.weights.push(w);
                }
            }
            s.offsets.push(s.joints.len() as u32);
        }
        s
    }
    pub fn to_dense(&self, j: usize) -> Vec<f32> {
        let v = self.offsets.len().saturating_sub(1);
        let mut d = vec![0.0; v * j];
        for vi in 0..v {
            for k in self.offsets[vi] as usize..self.offsets[vi + 1] as usize {
                d[vi * j + self.joints[k] as usize] += self.weights[k];
            }
        }
        d
    }
    pub fn of(&self, vi: usize) -> impl Iterator<Item = (usize, f32)> + '_ {
        let r = self.offsets[vi] as usize..self.offsets[vi + 1] as usize;
        self.joints[r.clone()].iter().zip(&self.weights[r]).map(|(&j, &w)| (j as usize, w))
    }
}

/// Sparse joint regressor rows: per joint, (vertex, weight) pairs.
#[derive(Debug, Clone, Default)]
pub struct SparseRegressor {
    pub rows: Vec<Vec<(u32, f32)>>,
}

impl SparseRegressor {
    pub fn from_dense(dense: &[f32], j: usize, v: usize) -> Self {
        let rows = dense
            .chunks_exact(v)
            .take(j)
            .map(|r| r.iter().enumerate().filter(|(_, &w)| w != 0.0).map(|(i, &w)| (i as u32, w)).collect())
            .collect();
        SparseRegressor { rows }
    }
    pub fn to_dense(&self, v: usize) -> Vec<f32> {
        let mut d = vec![0.0; self.rows.len() * v];
        for (ji, row) in self.rows.iter().enumerate() {
            for &(vi, w) in row {
                d[ji * v + vi as usize] += w;
            }
        }
        d
    }
    /// J = R · verts (verts: V×3 row-major) → J×3, accumulated in f64.
    pub fn apply(&self, verts: &[f32]) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.rows.len() * 3);
        for row in &self.rows {
            let mut acc = [0f64; 3];
            for &(vi, w) in row {
                let p = &verts[vi as usize * 3..vi as usize * 3 + 3];
                for c in 0..3 {
                    acc[c] += w as f64 * p[c] as f64;
                }
            }
            out.extend(acc.iter().map(|&x| x as f32));
        }
        out
    }
}

#[derive(Debug, Clone)]
pub struct BodyModel {
    pub kind: ModelKind,
    /// Where it was loaded from (for messages), if anywhere.
    pub source: Option<String>,
    pub joint_names: Vec<String>,
    /// Parent index per joint, -1 for the root; parents precede children.
    pub parents: Vec<i32>,
    pub v_template: Vec<f32>, // V × 3
    pub faces: Vec<[u32; 3]>,
    /// Shape directions, stored component-major: S × (V·3) (row s is one direction).
    pub shapedirs: Vec<f32>,
    pub num_betas: usize,
    /// Expression directions, E × (V·3).
    pub exprdirs: Vec<f32>,
    pub num_expression: usize,
    /// Pose correctives P × (V·3), P = 9·(J−1), or empty when the model has none.
    pub posedirs: Vec<f32>,
    pub j_regressor: SparseRegressor,
    pub weights: SparseWeights,
    /// SMPL-X: (left, right); MANO: the one hand in `left` or `right` according to its side.
    pub hand_left: Option<HandPca>,
    pub hand_right: Option<HandPca>,
}

impl BodyModel {
    pub fn num_vertices(&self) -> usize {
        self.v_template.len() / 3
    }
    pub fn num_joints(&self) -> usize {
        self.parents.len()
    }
    pub fn num_pose_correctives(&self) -> usize {
        if self.v_template.is_empty() { 0 } else { self.posedirs.len() / self.v_template.len() }
    }
    pub fn name(&self) -> &str {
        self.source.as_deref().unwrap_or("<model>")
    }

    /// v_template + Σ betas·shapedirs + Σ expression·exprdirs. Extra coefficients are an error,
    /// missing ones are zero.
    pub fn shaped_vertices(&self, betas: &[f32], expression: &[f32]) -> Result<Vec<f32>> {
        self.check_coeffs(betas.len(), expression.len())?;
        let mut v = self.v_template.clone();
        add_blend(&mut v, &self.shapedirs, betas);
        add_blend(&mut v, &self.exprdirs, expression);
        Ok(v)
    }

    pub fn check_coeffs(&self, nb: usize, ne: usize) -> Result<()> {
        if nb > self.num_betas {
            return Err(ModelError::invalid(self.name(), format!("{nb} betas given, the model has {}", self.num_betas)));
        }
        if ne > self.num_expression {
            return Err(ModelError::invalid(
                self.name(),
                format!("{ne} expression coefficients given, the model has {}", self.num_expression),
            ));
        }
        Ok(())
    }

    pub fn joints_rest(&self, betas: &[f32]) -> Result<Vec<f32>> {
        Ok(self.j_regressor.apply(&self.shaped_vertices(betas, &[])?))
    }

    /// Height (extent along Y) of the shaped mesh.
    pub fn height(&self, betas: &[f32]) -> Result<f32> {
        let v = self.shaped_vertices(betas, &[])?;
        let ys = v.chunks_exact(3).map(|p| p[1]);
        let (lo, hi) = ys.fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), y| (l.min(y), h.max(y)));
        Ok(if lo.is_finite() { hi - lo } else { 0.0 })
    }

    /// Structural checks every loader runs before handing a model out.
    pub fn validate(&self) -> Result<()> {
        let (v, j) = (self.num_vertices(), self.num_joints());
        let bad = |m: String| Err(ModelError::invalid(self.name(), m));
        if v == 0 || j == 0 {
            return bad(format!("empty model ({v} vertices, {j} joints)"));
        }
        if self.joint_names.len() != j {
            return bad(format!("{} joint names for {j} joints", self.joint_names.len()));
        }
        for (i, &p) in self.parents.iter().enumerate() {
            if (i == 0) != (p < 0) || p >= i as i32 {
                return bad(format!("joint {i} has parent {p}: the root must be joint 0 and parents must precede children"));
            }
        }
        if let Some(f) = self.faces.iter().find(|f| f.iter().any(|&x| x as usize >= v)) {
            return bad(format!("face {f:?} indexes past the {v} vertices"));
        }
        if self.shapedirs.len() != self.num_betas * v * 3 || self.exprdirs.len() != self.num_expression * v * 3 {
            return bad("shape/expression directions do not match the vertex count".into());
        }
        if !self.posedirs.is_empty() && self.posedirs.len() != 9 * (j - 1) * v * 3 {
            return bad(format!("posedirs has {} values, expected {}", self.posedirs.len(), 9 * (j - 1) * v * 3));
        }
        if self.weights.offsets.len() != v + 1 || self.weights.joints.iter().any(|&x| x as usize >= j) {
            return bad("skinning weights do not match the vertex/joint counts".into());
        }
        if self.j_regressor.rows.len() != j || self.j_regressor.rows.iter().flatten().any(|&(x, _)| x as usize >= v) {
            return bad("joint regressor does not match the vertex/joint counts".into());
        }
        let finite = |xs: &[f32]| xs.iter().all(|x| x.is_finite());
        for (name, xs) in [
            ("v_template", &self.v_template),
            ("shapedirs", &self.shapedirs),
            ("exprdirs", &self.exprdirs),
            ("posedirs", &self.posedirs),
            ("weights", &self.weights.weights),
        ] {
            if !finite(xs) {
                return bad(format!("'{name}' contains NaN or infinite values"));
            }
        }
        Ok(())
    }
}

/// v += Σ_s coeffs[s] · dirs[s] (dirs is S × len(v)).
pub fn add_blend(v: &mut [f32], dirs: &[f32], coeffs: &[f32]) {
    for (dir, &c) in dirs.chunks_exact(v.len()).zip(coeffs) {
        if c != 0.0 {
            v.iter_mut().zip(dir).for_each(|(x, d)| *x += c * d);
        }
    }
}

/// The 55 SMPL-X joints (smplx `joint_names.py`) and their parents.
pub const SMPLX_JOINT_NAMES: [&str; 55] = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "jaw",
    "left_eye_smplhf", "right_eye_smplhf", "left_index1", "left_index2", "left_index3", "left_middle1",
    "left_middle2", "left_middle3", "left_pinky1", "left_pinky2", "left_pinky3", "left_ring1",
    "left_ring2", "left_ring3", "left_thumb1", "left_thumb2", "left_thumb3", "right_index1",
    "right_index2", "right_index3", "right_middle1", "right_middle2", "right_middle3", "right_pinky1",
    "right_pinky2", "right_pinky3", "right_ring1", "right_ring2", "right_ring3", "right_thumb1",
    "right_thumb2", "right_thumb3",
];

pub const SMPLX_PARENTS: [i32; 55] = [
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 15, 15, 15, 20, 25, 26,
    20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38, 21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50,
    21, 52, 53,
];

pub const MANO_JOINT_NAMES: [&str; 16] = [
    "wrist", "index1", "index2", "index3", "middle1", "middle2", "middle3", "pinky1", "pinky2",
    "pinky3", "ring1", "ring2", "ring3", "thumb1", "thumb2", "thumb3",
];
