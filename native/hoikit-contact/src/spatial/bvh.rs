//! A binary bounding-volume hierarchy over triangles, built as a linear BVH (Lauterbach et al.
//! 2009; splits as in Karras 2012): triangles sorted by the Morton code of their centroid, each
//! range split where the highest differing code bit flips, so every split is an axis-aligned
//! plane. One sort and no per-node selection make it cheap enough to rebuild for a deforming body
//! every frame. Nodes are stored depth-first: the left child of node `i` is `i + 1`, and every
//! node covers a contiguous range of the reordered triangles.
use glam::DVec3;
use rayon::prelude::*;

pub const LEAF_SIZE: usize = 4;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub min: DVec3,
    pub max: DVec3,
}

impl Aabb {
    pub const EMPTY: Aabb = Aabb { min: DVec3::INFINITY, max: DVec3::NEG_INFINITY };

    pub fn of(points: &[DVec3]) -> Aabb {
        points.iter().fold(Aabb::EMPTY, |b, &p| b.grow(p))
    }
    pub fn grow(self, p: DVec3) -> Aabb {
        Aabb { min: self.min.min(p), max: self.max.max(p) }
    }
    /// Squared distance from `p` to the box (0 inside).
    pub fn distance_squared(&self, p: DVec3) -> f64 {
        (self.min - p).max(p - self.max).max(DVec3::ZERO).length_squared()
    }
    pub fn overlaps(&self, o: &Aabb) -> bool {
        self.min.cmple(o.max).all() && o.min.cmple(self.max).all()
    }
    pub fn extent(&self) -> DVec3 {
        (self.max - self.min).max(DVec3::ZERO)
    }
}

#[derive(Debug, Clone, Copy)]
pub struct Node {
    pub bounds: Aabb,
    /// Range of reordered triangles under this node.
    pub start: u32,
    pub end: u32,
    /// Index of the right child; 0 for a leaf (the root is never a right child).
    pub right: u32,
}

impl Node {
    pub fn is_leaf(&self) -> bool {
        self.right == 0
    }
}

/// Builds the hierarchy; returns the nodes and the order of the input triangles under them.
pub fn build(tris: &[[DVec3; 3]]) -> (Vec<Node>, Vec<u32>) {
    if tris.is_empty() {
        return (Vec::new(), Vec::new());
    }
    let keys = sorted_keys(tris);
    let mut nodes = split(&keys, 0);
    let order: Vec<u32> = keys.iter().map(|&k| k as u32).collect();
    // Bounds bottom-up: children follow their parent, so a reverse sweep sees them first.
    for i in (0..nodes.len()).rev() {
        let n = nodes[i];
        nodes[i].bounds = if n.is_leaf() {
            order[n.start as usize..n.end as usize].iter().fold(Aabb::EMPTY, |b, &k| tris[k as usize].iter().fold(b, |b, &p| b.grow(p)))
        } else {
            let (l, r) = (nodes[i + 1].bounds, nodes[n.right as usize].bounds);
            Aabb { min: l.min.min(r.min), max: l.max.max(r.max) }
        };
    }
    (nodes, order)
}

/// Bits per axis of the Morton code (30 bits in all, above the 32-bit triangle index).
const BITS: u32 = 10;

/// `code << 32 | triangle`, sorted: the code interleaves the quantised centroid coordinates.
fn sorted_keys(tris: &[[DVec3; 3]]) -> Vec<u64> {
    let centroids: Vec<DVec3> = tris.iter().map(|t| (t[0] + t[1] + t[2]) / 3.0).collect();
    let bounds = Aabb::of(&centroids);
    let scale = ((1u32 << BITS) - 1) as f64 / bounds.extent().max_element().max(f64::MIN_POSITIVE);
    let mut keys: Vec<u64> = centroids
        .iter()
        .enumerate()
        .map(|(i, &c)| {
            let q = ((c - bounds.min) * scale).to_array().map(|x| x.clamp(0.0, ((1u32 << BITS) - 1) as f64) as u32);
            (morton(q) << 32) | i as u64
        })
        .collect();
    keys.par_sort_unstable();
    keys
}

fn morton(q: [u32; 3]) -> u64 {
    spread(q[0]) << 2 | spread(q[1]) << 1 | spread(q[2])
}

/// The low 10 bits of `x`, two zero bits after each (bit k moves to bit 3k).
fn spread(x: u32) -> u64 {
    let mut x = (x & 0x3ff) as u64;
    x = (x | x << 16) & 0x0300_00ff;
    x = (x | x << 8) & 0x0300_f00f;
    x = (x | x << 4) & 0x030c_30c3;
    (x | x << 2) & 0x0924_9249
}

/// Subtrees this large are built on two threads.
const PARALLEL_SPLIT: usize = 4096;

/// The subtree over `keys` (starting at triangle slot `start`), its node indices relative to
/// its own root.
fn split(keys: &[u64], start: usize) -> Vec<Node> {
    if keys.len() < PARALLEL_SPLIT {
        let mut nodes = Vec::with_capacity(2 * keys.len() / LEAF_SIZE + 1);
        split_serial(keys, start, &mut nodes);
        return nodes;
    }
    let (me, mid) = (leaf(keys, start), cut(keys));
    let (left, right) = rayon::join(|| split(&keys[..mid], start), || split(&keys[mid..], start + mid));
    let mut nodes = Vec::with_capacity(1 + left.len() + right.len());
    let right_root = (1 + left.len()) as u32;
    nodes.push(Node { right: right_root, ..me });
    for (offset, part) in [(1, left), (right_root, right)] {
        nodes.extend(part.into_iter().map(|n| if n.is_leaf() { n } else { Node { right: n.right + offset, ..n } }));
    }
    nodes
}

fn split_serial(keys: &[u64], start: usize, nodes: &mut Vec<Node>) {
    let me = nodes.len();
    nodes.push(leaf(keys, start));
    if keys.len() <= LEAF_SIZE {
        return;
    }
    let mid = cut(keys);
    split_serial(&keys[..mid], start, nodes);
    nodes[me].right = nodes.len() as u32;
    split_serial(&keys[mid..], start + mid, nodes);
}

/// A node over `keys` with its bounds still to be set (and, for an internal node, its right child).
fn leaf(keys: &[u64], start: usize) -> Node {
    Node { bounds: Aabb::EMPTY, start: start as u32, end: (start + keys.len()) as u32, right: 0 }
}

/// Where the highest code bit that differs across the range turns from 0 to 1 (a plane between
/// two octree cells), or the middle when all codes are equal.
fn cut(keys: &[u64]) -> usize {
    let (first, last) = (keys[0] >> 32, keys[keys.len() - 1] >> 32);
    if first == last {
        return keys.len() / 2;
    }
    let bit = 63 - (first ^ last).leading_zeros();
    keys.partition_point(|&k| (k >> 32) & (1 << bit) == 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn morton_interleaves_x_y_z() {
        for k in 0..10 {
            assert_eq!(spread(1 << k), 1 << (3 * k));
        }
        assert_eq!(morton([1, 2, 4]), (1 << 2) | (1 << 4) | (1 << 6));
    }
}
