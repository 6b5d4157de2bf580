//! BVH (Biovision hierarchy) motion files: skeleton, channels, motion and forward kinematics.
//!
//! Our own reader rather than `bvh_anim` (2019, alpha, unmaintained, old dependencies): BVH is a
//! small text format, and owning the parser means every failure is a `ModelError` naming the file,
//! the line and the problem, and memory stays bounded by the file size whatever its header claims.
//!
//! Conventions:
//! - A joint's local rotation is the product of its per-axis rotations in the order its CHANNELS
//!   list them, angles in degrees, right-handed, acting on column vectors: `Zrotation Yrotation
//!   Xrotation` gives `R = Rz(z)·Ry(y)·Rx(x)`, i.e. intrinsic: about Z, then the new Y, then the
//!   new X. This is what Blender's importer does (its Euler order is the channel order reversed).
//! - The local translation is the OFFSET, with each position channel replacing its axis
//!   ([`PositionMode::Replace`]: what Blender's importer does, for the root and any other joint)
//!   or added to it ([`PositionMode::Add`]: what MakeHuman's reader does; its writer stores
//!   deltas, near zero on non-root joints, which replacing would collapse onto the parents).
//!   The mode applies to every joint; [`PositionMode::detect`] picks it per file.
//! - World: `G_j = G_parent · [R_j | t_j]`; a joint's world position is `G_j`'s translation.
//!   Positions are computed and returned in f64: f32 cannot hold 1e-6 on coordinates of ~100 units.
use crate::error::{ModelError, Result};
use crate::rotation::Mat3;
use glam::{DMat3, DVec3};
use rayon::prelude::*;
use std::ops::Range;
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    const ALL: [Channel; 6] =
        [Self::Xposition, Self::Yposition, Self::Zposition, Self::Xrotation, Self::Yrotation, Self::Zrotation];

    pub fn name(self) -> &'static str {
        ["Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"][self as usize]
    }
    fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name().eq_ignore_ascii_case(s))
    }
    pub fn axis(self) -> usize {
        self as usize % 3
    }
    pub fn is_rotation(self) -> bool {
        self as usize >= 3
    }
}

/// How position channels combine with the OFFSET (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PositionMode {
    Replace,
    Add,
}

impl PositionMode {
    /// `Add` when the non-root position channels stay nearer zero than their OFFSET over the whole
    /// motion (bones do not stretch, so one of the two must fit); otherwise, and when no non-root
    /// joint has position channels, `Replace`.
    pub fn detect(b: &Bvh) -> Self {
        let c = b.num_channels();
        let (mut to_zero, mut to_offset) = (0.0, 0.0);
        for row in b.motion.chunks_exact(c.max(1)) {
            for j in (0..b.num_joints()).filter(|&j| b.parents[j].is_some()) {
                for (ch, &v) in b.joint_channels(j, row).filter(|(ch, _)| !ch.is_rotation()) {
                    to_zero += v * v;
                    to_offset += (v - b.offsets[j][ch.axis()]).powi(2);
                }
            }
        }
        if to_zero < to_offset {
            Self::Add
        } else {
            Self::Replace
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct EndSite {
    pub parent: usize,
    pub offset: [f64; 3],
}

#[derive(Clone, Debug)]
pub struct Bvh {
    pub source: String,
    pub joint_names: Vec<String>,
    /// Parents precede their children; `None` for the root.
    pub parents: Vec<Option<usize>>,
    pub offsets: Vec<[f64; 3]>,
    pub channels: Vec<Vec<Channel>>,
    /// Column of each joint's first channel in a motion row.
    pub first_channel: Vec<usize>,
    pub end_sites: Vec<EndSite>,
    pub frame_time: f64,
    pub num_frames: usize,
    /// F × C channel values, row-major, as written (degrees, file units).
    pub motion: Vec<f64>,
    pub position_mode: PositionMode,
}

impl Bvh {
    pub fn num_joints(&self) -> usize {
        self.joint_names.len()
    }
    pub fn num_channels(&self) -> usize {
        self.channels.iter().map(Vec::len).sum()
    }
    pub fn rate(&self) -> f64 {
        1.0 / self.frame_time
    }

    fn row(&self, frame: usize) -> &[f64] {
        let c = self.num_channels();
        &self.motion[frame * c..(frame + 1) * c]
    }

    fn joint_channels<'a>(&'a self, j: usize, row: &'a [f64]) -> impl Iterator<Item = (Channel, &'a f64)> + 'a {
        self.channels[j].iter().copied().zip(&row[self.first_channel[j]..])
    }

    fn local_rotation(&self, j: usize, row: &[f64]) -> DMat3 {
        self.joint_channels(j, row).filter(|(ch, _)| ch.is_rotation()).fold(DMat3::IDENTITY, |r, (ch, &deg)| {
            let a = deg.to_radians();
            r * match ch.axis() {
                0 => DMat3::from_rotation_x(a),
                1 => DMat3::from_rotation_y(a),
                _ => DMat3::from_rotation_z(a),
            }
        })
    }

    fn local_translation(&self, j: usize, row: &[f64]) -> DVec3 {
        let mut t = self.offsets[j];
        for (ch, &v) in self.joint_channels(j, row).filter(|(ch, _)| !ch.is_rotation()) {
            match self.position_mode {
                PositionMode::Replace => t[ch.axis()] = v,
                PositionMode::Add => t[ch.axis()] += v,
            }
        }
        DVec3::from_array(t)
    }

    fn world_frame(&self, row: &[f64], out: &mut [[f64; 3]]) {
        let mut world_rot: Vec<DMat3> = Vec::with_capacity(out.len());
        for j in 0..out.len() {
            let (r, t) = (self.local_rotation(j, row), self.local_translation(j, row));
            let (g, p) = match self.parents[j] {
                Some(p) => (world_rot[p] * r, DVec3::from_array(out[p]) + world_rot[p] * t),
                None => (r, t),
            };
            world_rot.push(g);
            out[j] = p.to_array();
        }
    }

    /// Runs `f(motion row, per-joint output)` for each frame of `frames`, in parallel.
    fn per_frame<T: Copy + Default + Send>(&self, frames: Range<usize>, f: impl Fn(&[f64], &mut [T]) + Sync) -> Result<Vec<T>> {
        if frames.start > frames.end || frames.end > self.num_frames {
            let msg = format!("frames {}..{} are outside the file's 0..{}", frames.start, frames.end, self.num_frames);
            return Err(ModelError::invalid(&self.source, msg));
        }
        let j = self.num_joints();
        let mut out = vec![T::default(); frames.len() * j];
        out.par_chunks_mut(j).zip(frames.into_par_iter()).for_each(|(o, fr)| f(self.row(fr), o));
        Ok(out)
    }

    /// (n·J) row-major rotation matrices for the frames in `frames`.
    pub fn local_rotations(&self, frames: Range<usize>) -> Result<Vec<Mat3>> {
        self.per_frame(frames, |row, out: &mut [Mat3]| {
            for (j, o) in out.iter_mut().enumerate() {
                *o = self.local_rotation(j, row).transpose().to_cols_array().map(|x| x as f32);
            }
        })
    }

    /// (n·J) local translations (OFFSET combined with the position channels).
    pub fn local_translations(&self, frames: Range<usize>) -> Result<Vec<[f64; 3]>> {
        self.per_frame(frames, |row, out: &mut [[f64; 3]]| {
            for (j, o) in out.iter_mut().enumerate() {
                *o = self.local_translation(j, row).to_array();
            }
        })
    }

    /// (n·J) world joint positions, in file units.
    pub fn world_positions(&self, frames: Range<usize>) -> Result<Vec<[f64; 3]>> {
        self.per_frame(frames, |row, out| self.world_frame(row, out))
    }
}

pub fn read(path: &Path) -> Result<Bvh> {
    let data = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    parse(path, &data)
}

/// Parses BVH text; `path` only names the file in errors.
pub fn parse(path: &Path, data: &[u8]) -> Result<Bvh> {
    let text = String::from_utf8_lossy(data);
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let mut p = Parser { path, tokens: Tokens::new(text), skel: Skeleton::default() };
    p.keyword("HIERARCHY")?;
    p.hierarchy()?;
    let (num_frames, frame_time) = p.motion_header()?;
    let motion = p.motion(num_frames, text.len())?;
    let s = p.skel;
    let mut b = Bvh {
        source: path.display().to_string(),
        joint_names: s.names,
        parents: s.parents,
        offsets: s.offsets,
        first_channel: s.first_channel,
        channels: s.channels,
        end_sites: s.end_sites,
        frame_time,
        num_frames,
        motion,
        position_mode: PositionMode::Replace,
    };
    b.position_mode = PositionMode::detect(&b);
    Ok(b)
}

/// Lines end in `\n`, `\r\n` or a lone `\r`; numbered from 1.
struct Tokens<'a> {
    lines: Box<dyn Iterator<Item = (usize, &'a str)> + 'a>,
    line: usize,
    rest: std::str::SplitAsciiWhitespace<'a>,
}

impl<'a> Tokens<'a> {
    fn new(text: &'a str) -> Self {
        let lines = text.split('\n').flat_map(|l| l.strip_suffix('\r').unwrap_or(l).split('\r'));
        Tokens { lines: Box::new(lines.enumerate().map(|(i, l)| (i + 1, l))), line: 0, rest: "".split_ascii_whitespace() }
    }
    fn next(&mut self) -> Option<&'a str> {
        loop {
            if let Some(t) = self.rest.next() {
                return Some(t);
            }
            let (n, l) = self.lines.next()?;
            (self.line, self.rest) = (n, l.split_ascii_whitespace());
        }
    }
    fn rest_of_line(&mut self) -> Vec<&'a str> {
        self.rest.by_ref().collect()
    }
    fn next_line(&mut self) -> Option<&'a str> {
        let (n, l) = self.lines.next()?;
        self.line = n;
        Some(l)
    }
}

#[derive(Default)]
struct Skeleton {
    names: Vec<String>,
    parents: Vec<Option<usize>>,
    offsets: Vec<[f64; 3]>,
    channels: Vec<Vec<Channel>>,
    first_channel: Vec<usize>,
    end_sites: Vec<EndSite>,
    num_channels: usize,
}

#[derive(Clone, Copy)]
enum Node {
    Joint(usize),
    EndSite(usize),
}

/// A `{ … }` block being read.
struct Open {
    node: Node,
    line: usize,
    has_offset: bool,
    has_channels: bool,
    has_children: bool,
}

struct Parser<'a> {
    path: &'a Path,
    tokens: Tokens<'a>,
    skel: Skeleton,
}

/// A token as quoted in an error message: garbage can be megabytes long.
fn quote(t: &str) -> String {
    match t.char_indices().nth(40) {
        Some((i, _)) => format!("'{}…'", &t[..i]),
        None => format!("'{t}'"),
    }
}

fn finite(t: &str) -> std::result::Result<f64, String> {
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("{} is not a finite number", quote(t))),
        Err(_) => Err(format!("{} is not a number", quote(t))),
    }
}

impl<'a> Parser<'a> {
    fn err(&self, msg: impl std::fmt::Display) -> ModelError {
        ModelError::invalid(self.path, format!("line {}: {msg}", self.tokens.line))
    }
    fn token(&mut self, expected: &str) -> Result<&'a str> {
        self.tokens.next().ok_or_else(|| self.err(format!("the file ends where {expected} was expected")))
    }
    fn keyword(&mut self, kw: &str) -> Result<()> {
        let t = self.token(&format!("'{kw}'"))?;
        if t.eq_ignore_ascii_case(kw) {
            Ok(())
        } else {
            Err(self.err(format!("expected '{kw}', found {}", quote(t))))
        }
    }
    fn number(&mut self, what: &str) -> Result<f64> {
        let t = self.token(what)?;
        finite(t).map_err(|m| self.err(format!("{what}: {m}")))
    }
    fn describe(&self, node: Node) -> String {
        match node {
            Node::Joint(j) => format!("joint '{}'", self.skel.names[j]),
            Node::EndSite(e) => format!("the End Site of '{}'", self.skel.names[self.skel.end_sites[e].parent]),
        }
    }
    fn open(&self, node: Node) -> Open {
        Open { node, line: self.tokens.line, has_offset: false, has_channels: false, has_children: false }
    }

    /// Reads blocks up to and including the MOTION keyword.
    fn hierarchy(&mut self) -> Result<()> {
        let mut stack: Vec<Open> = Vec::new();
        loop {
            let Some(tok) = self.tokens.next() else {
                return Err(match stack.last() {
                    Some(o) => self.err(format!("the file ends inside {} opened at line {} (missing '}}')", self.describe(o.node), o.line)),
                    None => self.err("the file has no MOTION section"),
                });
            };
            let opened = match tok.to_ascii_uppercase().as_str() {
                "ROOT" => Some(self.root(&stack)?),
                "JOINT" => {
                    let parent = self.parent_of_child(stack.last_mut(), "JOINT")?;
                    Some(self.joint(Some(parent), "JOINT")?)
                }
                "END" => Some(self.end_site(stack.last_mut())?),
                "OFFSET" => self.offset(stack.last_mut()).map(|_| None)?,
                "CHANNELS" => self.channels(stack.last_mut()).map(|_| None)?,
                "}" => self.close(stack.pop()).map(|_| None)?,
                "MOTION" if stack.is_empty() && !self.skel.names.is_empty() => return Ok(()),
                "MOTION" => return Err(self.err("MOTION inside the hierarchy (a '}' is missing, or there is no ROOT)")),
                _ => return Err(self.err(format!("unexpected {} (expected JOINT, End Site, OFFSET, CHANNELS or '}}')", quote(tok)))),
            };
            stack.extend(opened);
        }
    }

    fn root(&mut self, stack: &[Open]) -> Result<Open> {
        if let Some(o) = stack.last() {
            return Err(self.err(format!("ROOT inside {}", self.describe(o.node))));
        }
        if !self.skel.names.is_empty() {
            return Err(self.err("a second ROOT: files with more than one skeleton are not supported"));
        }
        self.joint(None, "ROOT")
    }

    fn parent_of_child(&self, top: Option<&mut Open>, what: &str) -> Result<usize> {
        match top {
            Some(Open { node: Node::Joint(j), has_children, .. }) => {
                *has_children = true;
                Ok(*j)
            }
            Some(o) => Err(self.err(format!("{what} inside {}", self.describe(o.node)))),
            None => Err(self.err(format!("{what} outside the ROOT"))),
        }
    }

    /// The `{` ends the keyword's line or comes as the next token.
    fn open_brace(&mut self, words: &mut Vec<&'a str>) -> Result<()> {
        if words.last() == Some(&"{") {
            words.pop();
            return Ok(());
        }
        self.keyword("{")
    }

    fn joint(&mut self, parent: Option<usize>, kw: &str) -> Result<Open> {
        let open = self.open(Node::Joint(self.skel.names.len()));
        let mut words = self.tokens.rest_of_line();
        self.open_brace(&mut words)?;
        if words.is_empty() {
            return Err(ModelError::invalid(self.path, format!("line {}: {kw} without a name", open.line)));
        }
        let s = &mut self.skel;
        s.names.push(words.join(" "));
        s.parents.push(parent);
        s.offsets.push([0.0; 3]);
        s.channels.push(Vec::new());
        s.first_channel.push(s.num_channels);
        Ok(open)
    }

    /// `End Site`: anything after `Site` on its line is a name some writers add; it is ignored.
    fn end_site(&mut self, top: Option<&mut Open>) -> Result<Open> {
        let parent = self.parent_of_child(top, "End Site")?;
        self.keyword("Site")?;
        let open = self.open(Node::EndSite(self.skel.end_sites.len()));
        let mut words = self.tokens.rest_of_line();
        self.open_brace(&mut words)?;
        self.skel.end_sites.push(EndSite { parent, offset: [0.0; 3] });
        Ok(open)
    }

    fn offset(&mut self, top: Option<&mut Open>) -> Result<()> {
        let Some(o) = top else { return Err(self.err("OFFSET outside the ROOT")) };
        if o.has_offset {
            return Err(self.err(format!("a second OFFSET in {}", self.describe(o.node))));
        }
        let mut v = [0.0; 3];
        for x in &mut v {
            *x = self.number("OFFSET")?;
        }
        o.has_offset = true;
        match o.node {
            Node::Joint(j) => self.skel.offsets[j] = v,
            Node::EndSite(e) => self.skel.end_sites[e].offset = v,
        }
        Ok(())
    }

    fn channels(&mut self, top: Option<&mut Open>) -> Result<()> {
        let what = match top.as_deref() {
            None => Some("outside the ROOT".to_string()),
            Some(Open { node: Node::EndSite(_), .. }) => Some("in an End Site".to_string()),
            Some(o) if o.has_channels => Some(format!("a second time in {}", self.describe(o.node))),
            Some(o) if o.has_children => Some(format!("after the first child of {}", self.describe(o.node))),
            Some(_) => None,
        };
        if let Some(what) = what {
            return Err(self.err(format!("CHANNELS {what}")));
        }
        let (o, line) = (top.unwrap(), self.tokens.line);
        let Node::Joint(j) = o.node else { unreachable!("checked above") };
        let t = self.token("the channel count")?;
        let n: usize = t.parse().map_err(|_| self.err(format!("channel count {} is not a whole number", quote(t))))?;
        for _ in 0..n {
            let t = self.token("a channel name")?;
            let ch = Channel::parse(t)
                .ok_or_else(|| self.err(format!("{} is not a channel name (CHANNELS on line {line} lists {n})", quote(t))))?;
            self.skel.channels[j].push(ch);
        }
        self.skel.num_channels += n;
        o.has_channels = true;
        Ok(())
    }

    fn close(&self, popped: Option<Open>) -> Result<()> {
        let Some(o) = popped else { return Err(self.err("'}' without a matching '{'")) };
        let missing = match o.node {
            _ if !o.has_offset => "OFFSET",
            Node::Joint(_) if !o.has_channels => "CHANNELS",
            _ => return Ok(()),
        };
        Err(self.err(format!("{} (opened at line {}) has no {missing}", self.describe(o.node), o.line)))
    }

    /// `Frames: N` and `Frame Time: dt` (any float form, e.g. `.0083333`).
    fn motion_header(&mut self) -> Result<(usize, f64)> {
        self.keyword("Frames:")?;
        let t = self.token("the frame count")?;
        let frames: usize = t.parse().map_err(|_| self.err(format!("frame count {} is not a whole number", quote(t))))?;
        self.keyword("Frame")?;
        self.keyword("Time:")?;
        let dt = self.number("Frame Time")?;
        if dt <= 0.0 {
            return Err(self.err(format!("Frame Time {dt} is not positive")));
        }
        if !self.tokens.rest_of_line().is_empty() {
            return Err(self.err("unexpected text after the frame time"));
        }
        if self.skel.num_channels == 0 && frames > 0 {
            return Err(self.err(format!("the skeleton has no channels, yet the file declares {frames} frames")));
        }
        Ok((frames, dt))
    }

    /// One frame per non-blank line. Memory grows with the lines actually read, never with the
    /// declared frame count.
    fn motion(&mut self, frames: usize, text_len: usize) -> Result<Vec<f64>> {
        let c = self.skel.num_channels;
        let mut values = Vec::with_capacity(frames.saturating_mul(c).min(text_len / 2));
        let mut seen = 0;
        while let Some(line) = self.tokens.next_line() {
            let start = values.len();
            for t in line.split_ascii_whitespace() {
                values.push(finite(t).map_err(|m| self.err(format!("frame {seen}: {m}")))?);
            }
            match values.len() - start {
                0 => continue,
                _ if seen == frames => return Err(self.err(format!("more frame lines than 'Frames: {frames}'"))),
                n if n != c => return Err(self.err(format!("frame {seen} has {n} values, expected {c} (one per channel)"))),
                _ => seen += 1,
            }
        }
        if seen < frames {
            return Err(self.err(format!("the file ends after {seen} of the {frames} frames it declares")));
        }
        Ok(values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn test_data(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/bvh").join(name)
    }

    fn two_joints(root_channels: &str, values: &str) -> String {
        format!(
            "HIERARCHY\nROOT a\n{{\n\tOFFSET 0 0 0\n\tCHANNELS {root_channels}\n\tJOINT b\n\t{{\n\t\tOFFSET 1 0 0\n\
             \t\tCHANNELS 0\n\t\tEnd Site\n\t\t{{\n\t\t\tOFFSET 1 0 0\n\t\t}}\n\t}}\n}}\nMOTION\nFrames: 1\nFrame Time: 0.04\n{values}\n"
        )
    }

    fn parse_str(text: &str) -> Result<Bvh> {
        parse(Path::new("test.bvh"), text.as_bytes())
    }

    fn child_world(root_channels: &str, values: &str) -> [f64; 3] {
        parse_str(&two_joints(root_channels, values)).unwrap().world_positions(0..1).unwrap()[1]
    }

    fn assert_close(a: [f64; 3], b: [f64; 3]) {
        assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12), "{a:?} != {b:?}");
    }

    #[test]
    fn reads_the_cmu_file() {
        let b = read(&test_data("cmu_01_01.bvh")).unwrap();
        assert_eq!((b.num_joints(), b.num_channels(), b.num_frames), (31, 96, 2752));
        assert_eq!((b.frame_time, b.end_sites.len()), (0.0083333, 7));
        let names: Vec<_> = b.channels[0].iter().map(|c| c.name()).collect();
        assert_eq!(names, ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]);
        assert!(b.channels[1..].iter().all(|c| c == &[Channel::Zrotation, Channel::Yrotation, Channel::Xrotation]));
        assert_eq!(&b.motion[..3], &[9.3722, 17.8693, -17.3198]);
        assert_eq!(b.position_mode, PositionMode::Replace);
        assert_eq!(b.world_positions(0..1).unwrap()[0], [9.3722, 17.8693, -17.3198]);
    }

    #[test]
    fn makehuman_position_channels_are_deltas_to_the_offset() {
        let b = read(&test_data("makehuman_default163_pose.bvh")).unwrap();
        assert_eq!((b.num_joints(), b.num_channels(), b.num_frames, b.end_sites.len()), (163, 891, 1, 49));
        // 134 joints with 6 channels: the root and 133 others.
        assert_eq!(b.channels.iter().filter(|c| c.len() == 6).count(), 134);
        assert_eq!(b.position_mode, PositionMode::Add);
        let t = b.local_translations(0..1).unwrap();
        for j in (1..163).filter(|&j| b.channels[j].len() == 6) {
            let d = (0..3).map(|k| (t[j][k] - b.offsets[j][k]).abs()).fold(0.0, f64::max);
            assert!(d < 1e-3, "{}: {d}", b.joint_names[j]);
        }
    }

    #[test]
    fn quarter_turn_about_z_moves_the_child_onto_y() {
        assert_close(child_world("3 Zrotation Yrotation Xrotation", "90 0 0"), [0.0, 1.0, 0.0]);
    }

    #[test]
    fn rotation_is_the_product_in_channel_order() {
        // Rx(90)·Ry(90)·x̂ = ŷ, but Ry(90)·Rx(90)·x̂ = −ẑ.
        assert_close(child_world("3 Xrotation Yrotation Zrotation", "90 90 0"), [0.0, 1.0, 0.0]);
        assert_close(child_world("3 Zrotation Yrotation Xrotation", "0 90 90"), [0.0, 0.0, -1.0]);
        let r = parse_str(&two_joints("3 Zrotation Yrotation Xrotation", "0 90 90")).unwrap().local_rotations(0..1).unwrap()[0];
        let want = [0.0, 1.0, 0.0, 0.0, 0.0, -1.0, -1.0, 0.0, 0.0]; // Ry(90)·Rx(90), row-major
        assert!(r.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-6), "{r:?}");
    }

    #[test]
    fn root_position_channels_replace_the_offset() {
        let text = two_joints("6 Zposition Xposition Yposition Zrotation Yrotation Xrotation", "3 1 2 0 0 0").replace("OFFSET 0 0 0", "OFFSET 5 5 5");
        let b = parse_str(&text).unwrap();
        assert_eq!(b.world_positions(0..1).unwrap(), vec![[1.0, 2.0, 3.0], [2.0, 2.0, 3.0]]);
    }

    #[test]
    fn crlf_tabs_extra_whitespace_and_brace_on_the_keyword_line() {
        let text = two_joints("3 Zrotation Yrotation Xrotation", "90  0\t0   ").replace('\n', "\r\n").replace("ROOT a\r\n{", "ROOT a {");
        let b = parse_str(&format!("\u{feff}{text}\r\n\r\n")).unwrap();
        assert_close(b.world_positions(0..1).unwrap()[1], [0.0, 1.0, 0.0]);
        let cr_only = two_joints("3 Zrotation Yrotation Xrotation", "90 0 0").replace('\n', "\r");
        assert_eq!(parse_str(&cr_only).unwrap().num_frames, 1);
    }

    #[test]
    fn bad_files_name_the_line_and_the_problem() {
        let good = two_joints("3 Zrotation Yrotation Xrotation", "90 0 0");
        let cases: Vec<(String, &str)> = vec![
            (good[..good.find("End Site").unwrap()].to_string(), "line 10: the file ends inside joint 'b' opened at line 6"),
            (good[..good.find("MOTION").unwrap()].to_string(), "no MOTION section"),
            (good.replace("90 0 0", "90 0"), "line 19: frame 0 has 2 values, expected 3"),
            (good.replace("Frames: 1", "Frames: 3"), "the file ends after 1 of the 3 frames"),
            (good.replace("Frames: 1", "Frames: 1000000000000"), "after 1 of the 1000000000000 frames"),
            (good.replace("90 0 0", "90 abc 0"), "line 19: frame 0: 'abc' is not a number"),
            (good.replace("90 0 0", "90 nan 0"), "'nan' is not a finite number"),
            (good.replace("90 0 0", "90 0 -inf"), "'-inf' is not a finite number"),
            (good.replace("90 0 0", "90 0 0\n1 2 3"), "line 20: more frame lines than 'Frames: 1'"),
            (good.replace("OFFSET 1 0 0\n\t\tCHANNELS", "OFFSET 1 0 x\n\t\tCHANNELS"), "line 8: OFFSET: 'x' is not a number"),
            (good.replace("\t\tCHANNELS 0\n", ""), "joint 'b' (opened at line 6) has no CHANNELS"),
            (good.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation"), "'Wrotation' is not a channel name"),
            (good.replace("CHANNELS 3", "CHANNELS 99999999999999"), "'JOINT' is not a channel name"),
            (good.replace("Frame Time: 0.04", "Frame Time: 0"), "Frame Time 0 is not positive"),
            (good.replace("MOTION", "}\nMOTION"), "line 16: '}' without a matching '{'"),
            (good.replace("MOTION", "ROOT c\n{\nOFFSET 0 0 0\nCHANNELS 0\n}\nMOTION"), "line 16: a second ROOT"),
            (good.replace("\t\t}\n\t}\n", "\t\t}\n"), "MOTION inside the hierarchy"),
            (good.replace("JOINT b", "JOINT b\n{"), "unexpected '{'"),
            (good.replace("HIERARCHY", "HIERARCHX"), "line 1: expected 'HIERARCHY', found 'HIERARCHX'"),
        ];
        for (text, want) in cases {
            let e = parse_str(&text).unwrap_err().to_string();
            assert!(e.starts_with("test.bvh: ") && e.contains(want), "{e:?} lacks {want:?}");
        }
    }

    #[test]
    fn deep_nesting_needs_no_recursion() {
        let depth = 20_000;
        let mut text = String::from("HIERARCHY\n");
        for i in 0..depth {
            text += &format!("{} j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 1 Zrotation\n", if i == 0 { "ROOT" } else { "JOINT" });
        }
        text += &"}\n".repeat(depth);
        text += &format!("MOTION\nFrames: 1\nFrame Time: 1\n{}\n", "0 ".repeat(depth));
        let b = parse_str(&text).unwrap();
        assert_eq!(b.world_positions(0..1).unwrap()[depth - 1], [0.0, depth as f64, 0.0]);
        let unbalanced = text.replacen("}\n", "", 1);
        assert!(parse_str(&unbalanced).unwrap_err().to_string().contains("MOTION inside the hierarchy"));
    }

    struct XorShift(u64);
    impl XorShift {
        fn below(&mut self, n: usize) -> usize {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 % n.max(1) as u64) as usize
        }
    }

    const NASTY: [&[u8]; 16] = [
        b"nan", b"inf", b"1e308", b"-1e308", b"1000000000000", b"18446744073709551616", b"{", b"}", b"JOINT x",
        b"End Site", b"ROOT", b"MOTION", b"CHANNELS 6", b"OFFSET", b"\r", b"\xff\xfe",
    ];

    fn mutate(rng: &mut XorShift, data: &mut Vec<u8>) {
        let at = rng.below(data.len() + 1);
        match rng.below(5) {
            0 => data.truncate(at),
            1 if at < data.len() => data[at] = b"{} \n\r\t0.-ex\xff"[rng.below(12)],
            2 => drop(data.drain(at..(at + rng.below(64)).min(data.len()))),
            3 => {
                let chunk = data[at..(at + rng.below(200)).min(data.len())].to_vec();
                data.splice(at..at, chunk);
            }
            _ => drop(data.splice(at..at, NASTY[rng.below(NASTY.len())].iter().copied())),
        }
    }

    /// Seeded random mutations of real files (cargo-fuzz target: native/fuzz/fuzz_targets/bvh.rs).
    /// `BVH_FUZZ_ITERS` runs it longer.
    #[test]
    fn mutated_files_never_panic() {
        let cmu = std::fs::read_to_string(test_data("cmu_01_01.bvh")).unwrap();
        let cmu_head: String = cmu.lines().take(196).map(|l| format!("{l}\n")).collect::<String>().replace("Frames: 2752", "Frames: 8");
        let seeds = [
            cmu_head.into_bytes(),
            std::fs::read(test_data("makehuman_default163_pose.bvh")).unwrap(),
            two_joints("6 Xposition Yposition Zposition Zrotation Yrotation Xrotation", "1 2 3 90 0 0").into_bytes(),
        ];
        let iters: usize = std::env::var("BVH_FUZZ_ITERS").ok().and_then(|s| s.parse().ok()).unwrap_or(1500);
        let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
        for i in 0..iters {
            let mut data = seeds[i % seeds.len()].clone();
            for _ in 0..=rng.below(4) {
                mutate(&mut rng, &mut data);
            }
            let run = std::panic::catch_unwind(|| {
                if let Ok(b) = parse(Path::new("fuzz.bvh"), &data) {
                    let n = b.num_frames.min(2);
                    b.world_positions(0..n).unwrap();
                    b.local_rotations(0..n).unwrap();
                }
            });
            if run.is_err() {
                let out = std::env::temp_dir().join("bvh_fuzz_crash.bvh");
                std::fs::write(&out, &data).unwrap();
                panic!("iteration {i}: the parser panicked; input saved to {}", out.display());
            }
        }
    }
}
