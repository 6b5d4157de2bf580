//! PLY files (ascii, binary little/big endian): GRAB personal templates (vertices) and object
//! meshes (vertices and faces). Written here because the PLY crates are unmaintained.
use crate::error::{ModelError, Result};
use crate::obj::fan_triangles;
use std::path::Path;

#[derive(Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    Le,
    Be,
}

struct Property {
    name: String,
    ty: usize,                // scalar byte size
    float: bool,
    list_count: Option<usize>, // byte size of the list count, for list properties
}

struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

fn scalar(ty: &str) -> Option<(usize, bool)> {
    Some(match ty {
        "char" | "uchar" | "int8" | "uint8" => (1, false),
        "short" | "ushort" | "int16" | "uint16" => (2, false),
        "int" | "uint" | "int32" | "uint32" => (4, false),
        "float" | "float32" => (4, true),
        "double" | "float64" => (8, true),
        _ => return None,
    })
}

/// Reads the `vertex` element's x, y, z as a flat V×3 array.
pub fn read_vertices(path: &Path) -> Result<Vec<f32>> {
    read(path, false).map(|m| m.vertices)
}

/// Vertices (V×3) and triangles of a PLY mesh; polygons are fan-triangulated and every index is
/// checked against the vertex count.
pub fn read_mesh(path: &Path) -> Result<Mesh> {
    read(path, true)
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub vertices: Vec<f32>,
    pub faces: Vec<[u32; 3]>,
}

fn read(path: &Path, faces: bool) -> Result<Mesh> {
    let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    let bad = |m: String| ModelError::invalid(path, m);
    let (fmt, elements, body_start) = parse_header(&bytes).map_err(bad)?;
    let body = &bytes[body_start..];
    let mesh = match fmt {
        Format::Ascii => read_ascii(body, &elements, faces),
        _ => read_binary(body, &elements, fmt == Format::Le, faces),
    }
    .map_err(bad)?;
    let v = mesh.vertices.len() / 3;
    if let Some(f) = mesh.faces.iter().find(|f| f.iter().any(|&i| i as usize >= v)) {
        return Err(bad(format!("face {f:?} indexes past the {v} vertices")));
    }
    Ok(mesh)
}

fn parse_header(bytes: &[u8]) -> std::result::Result<(Format, Vec<Element>, usize), String> {
    let end = find(bytes, b"end_header").ok_or("not a PLY file (no end_header)")?;
    let nl = bytes[end..].iter().position(|&b| b == b'\n').ok_or("truncated header")? + end + 1;
    let text = std::str::from_utf8(&bytes[..end]).map_err(|_| "header is not text")?;
    let mut lines = text.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err("not a PLY file (missing 'ply' magic)".into());
    }
    let (mut fmt, mut elements) = (None, Vec::<Element>::new());
    for line in lines {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["format", f, ..] => {
                fmt = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::Le,
                    "binary_big_endian" => Format::Be,
                    other => return Err(format!("unknown PLY format '{other}'")),
                })
            }
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: count.parse().map_err(|_| format!("bad element count '{count}'"))?,
                props: vec![],
            }),
            ["property", "list", cnt, ty, name] => {
                let e = elements.last_mut().ok_or("property before element")?;
                let (c, _) = scalar(cnt).ok_or(format!("unknown type '{cnt}'"))?;
                let (s, f) = scalar(ty).ok_or(format!("unknown type '{ty}'"))?;
                e.props.push(Property { name: name.to_string(), ty: s, float: f, list_count: Some(c) });
            }
            ["property", ty, name] => {
                let e = elements.last_mut().ok_or("property before element")?;
                let (s, f) = scalar(ty).ok_or(format!("unknown type '{ty}'"))?;
                e.props.push(Property { name: name.to_string(), ty: s, float: f, list_count: None });
            }
            _ => {}
        }
    }
    let fmt = fmt.ok_or("missing format line")?;
    if !elements.iter().any(|e| e.name == "vertex") {
        return Err("no vertex element".into());
    }
    Ok((fmt, elements, nl))
}

fn find(h: &[u8], n: &[u8]) -> Option<usize> {
    h.windows(n.len()).position(|w| w == n)
}

fn xyz_columns(e: &Element) -> std::result::Result<[usize; 3], String> {
    let col = |n: &str| e.props.iter().position(|p| p.name == n && p.list_count.is_none()).ok_or(format!("vertex has no '{n}' property"));
    Ok([col("x")?, col("y")?, col("z")?])
}

/// The face element's list of corner indices (`vertex_indices` or `vertex_index`).
fn corner_column(e: &Element) -> std::result::Result<usize, String> {
    let is_corners = |p: &Property| p.list_count.is_some() && (p.name == "vertex_indices" || p.name == "vertex_index");
    e.props.iter().position(is_corners).ok_or("face element has no vertex_indices list".into())
}

/// What to keep of an element: vertex coordinates, face corners, or nothing.
enum Wanted {
    Xyz([usize; 3]),
    Corners(usize),
    Skip,
}

fn wanted(e: &Element, faces: bool) -> std::result::Result<Wanted, String> {
    Ok(match e.name.as_str() {
        "vertex" => Wanted::Xyz(xyz_columns(e)?),
        "face" if faces => Wanted::Corners(corner_column(e)?),
        _ => Wanted::Skip,
    })
}

fn read_ascii(body: &[u8], elements: &[Element], faces: bool) -> std::result::Result<Mesh, String> {
    let text = std::str::from_utf8(body).map_err(|_| "ascii body is not text")?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let mut mesh = Mesh::default();
    for e in elements {
        let want = wanted(e, faces)?;
        for i in 0..e.count {
            let line = lines.next().ok_or(format!("truncated: {i} of {} {} rows", e.count, e.name))?;
            match want {
                Wanted::Xyz(cols) => {
                    let vals: Vec<&str> = line.split_whitespace().collect();
                    for &c in &cols {
                        let v: f32 = vals.get(c).and_then(|s| s.parse().ok()).ok_or(format!("vertex {i}: bad number"))?;
                        mesh.vertices.push(v);
                    }
                }
                // ascii rows are only parsed up to the corner list, which PLY writers put first.
                Wanted::Corners(0) => {
                    let mut nums = line.split_whitespace().map(|s| s.parse::<u32>().map_err(|_| format!("face {i}: bad index '{s}'")));
                    let n = nums.next().ok_or(format!("face {i}: empty row"))?? as usize;
                    let corners = nums.take(n).collect::<std::result::Result<Vec<_>, _>>()?;
                    if corners.len() != n {
                        return Err(format!("face {i}: fewer than {n} indices"));
                    }
                    fan_triangles(&corners, &mut mesh.faces);
                }
                Wanted::Corners(_) => return Err("face rows with properties before the index list are not supported in ascii PLY".into()),
                Wanted::Skip => {}
            }
        }
        if matches!(want, Wanted::Xyz(_)) && !faces {
            break;
        }
    }
    Ok(mesh)
}

fn read_binary(body: &[u8], elements: &[Element], le: bool, faces: bool) -> std::result::Result<Mesh, String> {
    let mut pos = 0usize;
    let take = |pos: &mut usize, n: usize| -> std::result::Result<&[u8], String> {
        let s = pos.checked_add(n).and_then(|end| body.get(*pos..end)).ok_or("truncated binary body")?;
        *pos += n;
        Ok(s)
    };
    let mut mesh = Mesh::default();
    for e in elements {
        let want = wanted(e, faces)?;
        let mut corners = Vec::new();
        for _ in 0..e.count {
            let mut row = [0f32; 3];
            for (pi, p) in e.props.iter().enumerate() {
                let count = match p.list_count {
                    Some(c) => number(take(&mut pos, c)?, false, le) as usize,
                    None => 1,
                };
                let raw = take(&mut pos, p.ty.checked_mul(count).ok_or("list too long")?)?;
                match want {
                    Wanted::Xyz(cols) => {
                        if let Some(k) = cols.iter().position(|&x| x == pi) {
                            row[k] = number(raw, p.float, le) as f32;
                        }
                    }
                    Wanted::Corners(c) if c == pi => {
                        corners.clear();
                        corners.extend(raw.chunks_exact(p.ty).map(|b| number(b, false, le) as u32));
                        fan_triangles(&corners, &mut mesh.faces);
                    }
                    _ => {}
                }
            }
            if matches!(want, Wanted::Xyz(_)) {
                mesh.vertices.extend_from_slice(&row);
            }
        }
        if matches!(want, Wanted::Xyz(_)) && !faces {
            break;
        }
    }
    Ok(mesh)
}

fn number(b: &[u8], float: bool, le: bool) -> f64 {
    let mut a = [0u8; 8];
    a[..b.len()].copy_from_slice(b);
    if !le {
        a[..b.len()].reverse();
    }
    match (b.len(), float) {
        (4, true) => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
        (8, true) => f64::from_le_bytes(a),
        (1, _) => a[0] as f64,
        (2, _) => u16::from_le_bytes([a[0], a[1]]) as f64,
        _ => u32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, bytes: &[u8]) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("hoikit-ply-{}-{name}", std::process::id()));
        std::fs::write(&p, bytes).unwrap();
        p
    }

    #[test]
    fn ascii_and_binary_agree() {
        let header = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
        let a = write("a.ply", format!("{header}1 2 3\n4 5 6.5\n3 0 1 1\n").as_bytes());
        assert_eq!(read_vertices(&a).unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.5]);
        let mut b = header.replace("ascii", "binary_little_endian").into_bytes();
        for v in [1f32, 2.0, 3.0, 4.0, 5.0, 6.5] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        let bp = write("b.ply", &b);
        assert_eq!(read_vertices(&bp).unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.5]);
        let t = write("t.ply", &b[..b.len() - 3]);
        assert!(read_vertices(&t).unwrap_err().to_string().contains("truncated"));
        assert!(read_vertices(&write("n.ply", b"hello")).is_err());
    }

    #[test]
    fn meshes_keep_faces_and_split_quads() {
        let header = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n";
        let a = write("q.ply", format!("{header}0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n3 0 2 3\n").as_bytes());
        let m = read_mesh(&a).unwrap();
        assert_eq!(m.vertices.len(), 12);
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3], [0, 2, 3]]);
        let mut b = header.replace("ascii", "binary_big_endian").into_bytes();
        (0..12).for_each(|i| b.extend_from_slice(&(i as f32).to_be_bytes()));
        for f in [[0i32, 1, 2], [1, 2, 4]] {
            b.push(3);
            f.iter().for_each(|x| b.extend_from_slice(&x.to_be_bytes()));
        }
        let e = read_mesh(&write("bad.ply", &b)).unwrap_err().to_string();
        assert!(e.contains("indexes past the 4 vertices"), "{e}");
        assert_eq!(read_vertices(&write("bad.ply", &b)).unwrap().len(), 12);
    }
}
