//! Marker layouts (docs/layouts.md): which surface point of a body model (or of an object's mesh)
//! each mocap marker label sits on, and how far off the skin. A layout is a user-editable JSON
//! file; this module parses and validates it, matches a capture's labels to it (ignoring subject
//! prefixes and case), and turns it into the [`MarkerSpec`]s the fitters consume.
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

pub const FORMAT: &str = "hoikit-marker-layout";
pub const VERSION: u32 = 1;
/// Offsets beyond this are certainly a unit mistake (mm written as m).
const MAX_OFFSET_M: f32 = 0.1;
const BARYCENTRIC_TOLERANCE: f32 = 1e-3;

/// One marker as the fitters see it: a vertex, or a point on a face by barycentric weights
/// (then `vertex` is the face corner with the largest weight), pushed `offset_m` along the normal.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerSpec {
    pub label: String,
    pub vertex: u32,
    pub offset_m: f32,
    pub face: Option<(u32, [f32; 3])>,
    /// The rigid segment the marker marks (an index per distinct `segment` name of the layout).
    pub segment: Option<u16>,
    /// Placed where the subject's lab put it, not on a landmark (see `MarkerEntry::free`).
    pub free: bool,
}

#[derive(Debug, thiserror::Error)]
#[error("{source_name}: {msg}")]
pub struct LayoutError {
    pub source_name: String,
    pub msg: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelRef {
    /// Model kind the vertex numbers refer to: "open", "smplx", "mesh", …
    pub kind: String,
    pub vertices: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerEntry {
    pub label: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vertex: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub face: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub barycentric: Option<[f32; 3]>,
    /// Distance from the skin along the surface normal, metres; None = the layout default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_m: Option<f32>,
    /// Body part, informative ("head", "left_hand", …).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub part: Option<String>,
    /// A rigid segment this marker is a landmark of ("head", "thorax", "pelvis"): the body fit
    /// may adapt the segment's markers to the subject, but not turn them all together.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segment: Option<String>,
    /// The marker's place along the body varies from subject to subject (the asymmetric
    /// thigh, shank and arm markers of marker sets): the fit slides it freely. Every other
    /// marker is a landmark and keeps near its layout place.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub free: bool,
    /// Other labels the same marker goes by (e.g. RBAC for RBAK).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub aliases: Vec<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Layout {
    pub format: String,
    pub version: u32,
    #[serde(default)]
    pub name: String,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub description: String,
    pub model: ModelRef,
    #[serde(default)]
    pub default_offset_m: f32,
    pub markers: Vec<MarkerEntry>,
}

/// How a capture's labels relate to a layout.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LabelMatch {
    /// Per capture label: the layout marker it is, if any.
    pub marker_of_label: Vec<Option<usize>>,
    /// Capture labels that are no marker of the layout (reported, ignored).
    pub unknown: Vec<usize>,
    /// Capture labels naming a layout marker that an earlier label already took.
    pub duplicate: Vec<usize>,
    /// Layout markers that no capture label names.
    pub missing: Vec<usize>,
}

/// A label as matched: without any `Subject:` prefix, trimmed, case-folded.
pub fn normalise_label(label: &str) -> String {
    label.rsplit(':').next().unwrap_or("").trim().to_lowercase()
}

impl Layout {
    /// Parses and validates a layout; `source_name` (a file name) prefixes every error.
    pub fn from_json(text: &str, source_name: &str) -> Result<Layout, LayoutError> {
        let layout: Layout = serde_json::from_str(text).map_err(|e| error(source_name, format!("not a valid layout: {e}")))?;
        layout.validate(source_name)?;
        Ok(layout)
    }

    /// One marker per line, so hand edits and diffs stay readable.
    pub fn to_json(&self) -> String {
        #[derive(Serialize)]
        struct Header<'a> {
            format: &'a str,
            version: u32,
            name: &'a str,
            description: &'a str,
            model: &'a ModelRef,
            default_offset_m: f32,
        }
        let l = self;
        let header = Header { format: &l.format, version: l.version, name: &l.name, description: &l.description, model: &l.model, default_offset_m: l.default_offset_m };
        let header = serde_json::to_string_pretty(&header).expect("a layout header serialises");
        let markers: Vec<String> =
            self.markers.iter().map(|m| format!("    {}", serde_json::to_string(m).expect("a marker serialises"))).collect();
        format!("{},\n  \"markers\": [\n{}\n  ]\n}}\n", header.trim_end().trim_end_matches('}').trim_end(), markers.join(",\n"))
    }

    pub fn validate(&self, source_name: &str) -> Result<(), LayoutError> {
        let fail = |msg: String| Err(error(source_name, msg));
        if self.format != FORMAT {
            return fail(format!("format is '{}', expected '{FORMAT}'", self.format));
        }
        if self.version != VERSION {
            return fail(format!("version {} is not supported (this hoikit reads version {VERSION})", self.version));
        }
        check_offset(self.default_offset_m, "default_offset_m").or_else(fail)?;
        let mut seen: HashMap<String, &str> = HashMap::new();
        for m in &self.markers {
            check_entry(m).map_err(|msg| error(source_name, format!("marker '{}': {msg}", m.label)))?;
            for name in std::iter::once(&m.label).chain(&m.aliases) {
                if let Some(first) = seen.insert(normalise_label(name), &m.label) {
                    return fail(format!("label '{name}' of marker '{}' is already used by marker '{first}'", m.label));
                }
            }
        }
        Ok(())
    }

    /// Checks the layout against a model's vertex and face counts.
    pub fn check_model(&self, source_name: &str, vertices: usize, faces: usize) -> Result<(), LayoutError> {
        let fail = |msg: String| Err(error(source_name, msg));
        if self.model.vertices != vertices {
            return fail(format!(
                "the layout is for a {} model with {} vertices; this model has {vertices}",
                self.model.kind, self.model.vertices
            ));
        }
        for m in &self.markers {
            match (m.vertex, m.face) {
                (Some(v), _) if v as usize >= vertices => {
                    return fail(format!("marker '{}' names vertex {v}; the model has {vertices} vertices", m.label))
                }
                (_, Some(f)) if f as usize >= faces => {
                    return fail(format!("marker '{}' names face {f}; the model has {faces} faces", m.label))
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// The fitters' specs for layout markers `which` (indices into `markers`), after
    /// [`check_model`](Self::check_model); `faces` resolves the corner vertex of face markers.
    pub fn specs(&self, which: &[usize], faces: &[[u32; 3]]) -> Vec<MarkerSpec> {
        let mut segments: Vec<&str> = vec![];
        for s in self.markers.iter().filter_map(|m| m.segment.as_deref()) {
            if !segments.contains(&s) {
                segments.push(s);
            }
        }
        which
            .iter()
            .map(|&i| {
                let m = &self.markers[i];
                let offset_m = m.offset_m.unwrap_or(self.default_offset_m);
                let face = m.face.zip(m.barycentric).map(|(f, b)| (f, normalised(b)));
                let vertex = match (m.vertex, face) {
                    (Some(v), _) => v,
                    (None, Some((f, b))) => faces[f as usize][argmax(&b)],
                    (None, None) => unreachable!("validate() requires a vertex or a face"),
                };
                let segment = m.segment.as_deref().and_then(|s| segments.iter().position(|&x| x == s)).map(|i| i as u16);
                MarkerSpec { label: m.label.clone(), vertex, offset_m, face, segment, free: m.free }
            })
            .collect()
    }

    /// Matches capture labels (subject prefixes and case ignored, aliases accepted).
    pub fn match_labels<S: AsRef<str>>(&self, labels: &[S]) -> LabelMatch {
        let index: HashMap<String, usize> = self
            .markers
            .iter()
            .enumerate()
            .flat_map(|(i, m)| std::iter::once(&m.label).chain(&m.aliases).map(move |n| (normalise_label(n), i)))
            .collect();
        let mut out = LabelMatch::default();
        let mut taken = vec![false; self.markers.len()];
        for (k, label) in labels.iter().enumerate() {
            let found = index.get(&normalise_label(label.as_ref())).copied();
            match found {
                Some(i) if taken[i] => {
                    out.duplicate.push(k);
                    out.marker_of_label.push(None);
                }
                Some(i) => {
                    taken[i] = true;
                    out.marker_of_label.push(Some(i));
                }
                None => {
                    out.unknown.push(k);
                    out.marker_of_label.push(None);
                }
            }
        }
        out.missing = (0..self.markers.len()).filter(|&i| !taken[i]).collect();
        out
    }
}

fn error(source_name: &str, msg: String) -> LayoutError {
    LayoutError { source_name: source_name.to_string(), msg }
}

fn check_offset(offset: f32, what: &str) -> Result<(), String> {
    if !offset.is_finite() || offset.abs() > MAX_OFFSET_M {
        return Err(format!("{what} is {offset}; offsets are metres, at most {MAX_OFFSET_M} (did you write mm?)"));
    }
    Ok(())
}

fn check_entry(m: &MarkerEntry) -> Result<(), String> {
    if normalise_label(&m.label).is_empty() {
        return Err("empty label".into());
    }
    if let Some(o) = m.offset_m {
        check_offset(o, "offset_m")?;
    }
    match (m.vertex, m.face, m.barycentric) {
        (Some(_), None, None) => Ok(()),
        (None, Some(_), Some(b)) => {
            let sum: f32 = b.iter().sum();
            if b.iter().any(|w| !w.is_finite() || *w < -BARYCENTRIC_TOLERANCE) || (sum - 1.0).abs() > BARYCENTRIC_TOLERANCE {
                return Err(format!("barycentric {b:?} must be 3 weights ≥ 0 that sum to 1"));
            }
            Ok(())
        }
        (None, Some(_), None) => Err("a face needs its 'barycentric' weights".into()),
        _ => Err("give either 'vertex' or 'face' + 'barycentric'".into()),
    }
}

fn normalised(b: [f32; 3]) -> [f32; 3] {
    let b = b.map(|w| w.max(0.0));
    let s: f32 = b.iter().sum();
    b.map(|w| w / s)
}

fn argmax(b: &[f32; 3]) -> usize {
    (0..3).max_by(|&i, &j| b[i].total_cmp(&b[j])).unwrap()
}

/// Marker positions on a mesh (`vertices` V×3 flat, triangles `faces`): each spec's vertex or
/// barycentric face point, moved `offset_m` along the area-weighted vertex normal (the face
/// normal for face points).
pub fn surface_points(vertices: &[f32], faces: &[[u32; 3]], specs: &[MarkerSpec]) -> Vec<[f32; 3]> {
    let v = |i: u32| glam::Vec3::from_slice(&vertices[3 * i as usize..3 * i as usize + 3]);
    let needs_vertex_normals = specs.iter().any(|s| s.face.is_none() && s.offset_m != 0.0);
    let normals = if needs_vertex_normals { vertex_normals(vertices, faces) } else { Vec::new() };
    specs
        .iter()
        .map(|s| {
            let (point, normal) = match s.face {
                Some((f, b)) => {
                    let [a, bb, c] = faces[f as usize].map(v);
                    (a * b[0] + bb * b[1] + c * b[2], (bb - a).cross(c - a).normalize_or_zero())
                }
                None => (v(s.vertex), normals.get(s.vertex as usize).copied().unwrap_or_default()),
            };
            (point + normal * s.offset_m).to_array()
        })
        .collect()
}

fn vertex_normals(vertices: &[f32], faces: &[[u32; 3]]) -> Vec<glam::Vec3> {
    let v = |i: u32| glam::Vec3::from_slice(&vertices[3 * i as usize..3 * i as usize + 3]);
    let mut n = vec![glam::Vec3::ZERO; vertices.len() / 3];
    for f in faces {
        let area_normal = (v(f[1]) - v(f[0])).cross(v(f[2]) - v(f[0]));
        for &i in f {
            n[i as usize] += area_normal;
        }
    }
    n.iter().map(|x| x.normalize_or_zero()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = r#"{
      "format": "hoikit-marker-layout", "version": 1, "name": "t",
      "model": {"kind": "mesh", "vertices": 4}, "default_offset_m": 0.0095,
      "markers": [
        {"label": "LFHD", "vertex": 1, "part": "head", "segment": "head"},
        {"label": "RBAK", "vertex": 2, "offset_m": 0.0, "aliases": ["RBAC"], "free": true},
        {"label": "TIP", "face": 1, "barycentric": [0.2, 0.7, 0.1], "segment": "hand"}
      ]}"#;

    /// A unit tetrahedron with outward faces.
    fn tetra() -> (Vec<f32>, Vec<[u32; 3]>) {
        (vec![0., 0., 0., 1., 0., 0., 0., 1., 0., 0., 0., 1.], vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    }

    #[test]
    fn parses_round_trips_and_resolves_specs() {
        let layout = Layout::from_json(TEXT, "t.json").unwrap();
        assert_eq!(Layout::from_json(&layout.to_json(), "again").unwrap(), layout);
        assert_eq!(layout.to_json().lines().filter(|l| l.contains("\"label\"")).count(), 3);
        let (_, faces) = tetra();
        let specs = layout.specs(&[0, 1, 2], &faces);
        assert_eq!((specs[0].vertex, specs[0].offset_m), (1, 0.0095));
        assert_eq!(specs[1].offset_m, 0.0);
        assert_eq!(specs[2].vertex, 1); // corner with weight 0.7 of face [0, 1, 3]
        assert_eq!(specs[2].face, Some((1, [0.2, 0.7, 0.1])));
        // segments are numbered in the layout's order of first use; unmarked markers are landmarks
        assert_eq!(specs.iter().map(|s| (s.segment, s.free)).collect::<Vec<_>>(),
                   vec![(Some(0), false), (None, true), (Some(1), false)]);
        assert_eq!(layout.specs(&[2], &faces)[0].segment, Some(1), "a subset keeps the layout's numbers");
        let json = layout.to_json();
        assert!(!json.lines().find(|l| l.contains("LFHD")).unwrap().contains("free"), "defaults are not written");
    }

    #[test]
    fn labels_match_without_prefix_or_case_and_report_the_rest() {
        let layout = Layout::from_json(TEXT, "t.json").unwrap();
        let m = layout.match_labels(&["Takeo:lfhd", "Takeo:RBAC", "Other:LFHD", "XYZ"]);
        assert_eq!(m.marker_of_label, vec![Some(0), Some(1), None, None]);
        assert_eq!((m.unknown, m.duplicate, m.missing), (vec![3], vec![2], vec![2]));
    }

    #[test]
    fn surface_points_follow_normals_and_barycentrics() {
        let layout = Layout::from_json(TEXT, "t.json").unwrap();
        let (verts, faces) = tetra();
        let pts = surface_points(&verts, &faces, &layout.specs(&[0, 2], &faces));
        // Vertex 1 = (1,0,0): area normals (0,0,−1) + (0,−1,0) + (1,1,1) of its faces sum to +X.
        let expected = glam::Vec3::X * 1.0095;
        assert!((glam::Vec3::from(pts[0]) - expected).length() < 1e-6, "{:?}", pts[0]);
        // Face 1 lies in y = 0 with outward normal −Y; the point is 0.7·v1 + 0.1·v3.
        let expected = glam::Vec3::new(0.7, -0.0095, 0.1);
        assert!((glam::Vec3::from(pts[1]) - expected).length() < 1e-6, "{:?}", pts[1]);
    }

    #[test]
    fn bad_layouts_name_the_file_and_the_problem() {
        let bad = |edit: (&str, &str)| Layout::from_json(&TEXT.replace(edit.0, edit.1), "bad.json").unwrap_err().to_string();
        assert!(bad(("\"vertex\": 2,", "")).contains("marker 'RBAK': give either"));
        assert!(bad(("\"RBAC\"", "\"lfhd\"")).contains("already used by marker 'LFHD'"));
        assert!(bad(("0.0095", "9.5")).contains("did you write mm"));
        assert!(bad(("[0.2, 0.7, 0.1]", "[0.2, 0.7, 0.3]")).contains("sum to 1"));
        assert!(bad(("\"part\"", "\"prat\"")).starts_with("bad.json: not a valid layout: unknown field `prat`"));
        assert!(bad(("\"version\": 1", "\"version\": 7")).contains("version 7"));
        let layout = Layout::from_json(TEXT, "t.json").unwrap();
        let e = layout.check_model("t.json", 10475, 20908).unwrap_err().to_string();
        assert_eq!(e, "t.json: the layout is for a mesh model with 4 vertices; this model has 10475");
        let mut far = layout.clone();
        far.model.vertices = 2;
        assert!(far.check_model("t.json", 2, 4).unwrap_err().to_string().contains("names vertex 2; the model has 2"));
        assert!(layout.check_model("t.json", 4, 1).unwrap_err().to_string().contains("names face 1"));
    }
}
