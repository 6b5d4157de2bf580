//! Vertex positions from a PLY file (ascii, binary little/big endian): GRAB personal templates.
//! Written here because only the vertex positions are needed and the PLY crates are unmaintained.
use crate::error::{ModelError, Result};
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
    let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    let bad = |m: String| ModelError::invalid(path, m);
    let (fmt, elements, body_start) = parse_header(&bytes).map_err(bad)?;
    let body = &bytes[body_start..];
    match fmt {
        Format::Ascii => read_ascii(body, &elements),
        _ => read_binary(body, &elements, fmt == Format::Le),
    }
    .map_err(bad)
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

fn read_ascii(body: &[u8], elements: &[Element]) -> std::result::Result<Vec<f32>, String> {
    let text = std::str::from_utf8(body).map_err(|_| "ascii body is not text")?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    for e in elements {
        if e.name != "vertex" {
            lines.by_ref().take(e.count).count();
            continue;
        }
        let cols = xyz_columns(e)?;
        let mut out = Vec::with_capacity(e.count * 3);
        for i in 0..e.count {
            let line = lines.next().ok_or(format!("truncated: {i} of {} vertices", e.count))?;
            let vals: Vec<&str> = line.split_whitespace().collect();
            for &c in &cols {
                let v: f32 = vals.get(c).and_then(|s| s.parse().ok()).ok_or(format!("vertex {i}: bad number"))?;
                out.push(v);
            }
        }
        return Ok(out);
    }
    unreachable!("parse_header guarantees a vertex element")
}

fn read_binary(body: &[u8], elements: &[Element], le: bool) -> std::result::Result<Vec<f32>, String> {
    let mut pos = 0usize;
    let take = |pos: &mut usize, n: usize| -> std::result::Result<&[u8], String> {
        let s = body.get(*pos..*pos + n).ok_or("truncated binary body")?;
        *pos += n;
        Ok(s)
    };
    for e in elements {
        let cols = if e.name == "vertex" { Some(xyz_columns(e)?) } else { None };
        let mut out = Vec::with_capacity(if cols.is_some() { e.count * 3 } else { 0 });
        for _ in 0..e.count {
            let mut row = [0f32; 3];
            for (pi, p) in e.props.iter().enumerate() {
                let count = match p.list_count {
                    Some(c) => number(take(&mut pos, c)?, false, le) as usize,
                    None => 1,
                };
                let raw = take(&mut pos, p.ty * count)?;
                if let Some(k) = cols.and_then(|c| c.iter().position(|&x| x == pi)) {
                    row[k] = number(raw, p.float, le) as f32;
                }
            }
            if cols.is_some() {
                out.extend_from_slice(&row);
            }
        }
        if cols.is_some() {
            return Ok(out);
        }
    }
    unreachable!("parse_header guarantees a vertex element")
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
}
