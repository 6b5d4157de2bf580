//! A binary bounding-volume hierarchy over triangles, built by median splits along the longest
//! axis of the centroids (fast enough to rebuild per frame for a deforming body). Nodes are stored
//! depth-first: the left child of node `i` is `i + 1`, and every node covers a contiguous range of
//! the reordered triangles.
use glam::DVec3;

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
    pub fn contains(&self, p: DVec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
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
    pub fn len(&self) -> usize {
        (self.end - self.start) as usize
    }
}

/// Builds the hierarchy; returns the nodes and the order of the input triangles under them.
pub fn build(tris: &[[DVec3; 3]]) -> (Vec<Node>, Vec<u32>) {
    let mut order: Vec<u32> = (0..tris.len() as u32).collect();
    if tris.is_empty() {
        return (Vec::new(), order);
    }
    let centroids: Vec<DVec3> = tris.iter().map(|t| (t[0] + t[1] + t[2]) / 3.0).collect();
    let mut nodes = split(&centroids, &mut order, 0);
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

/// Subtrees this large are built on two threads.
const PARALLEL_SPLIT: usize = 4096;

/// The subtree over `order` (which it reorders), its node indices relative to its own root.
fn split(centroids: &[DVec3], order: &mut [u32], start: usize) -> Vec<Node> {
    if order.len() < PARALLEL_SPLIT {
        let mut nodes = Vec::with_capacity(2 * order.len() / LEAF_SIZE + 1);
        split_serial(centroids, order, start, &mut nodes);
        return nodes;
    }
    let (me, mid) = (leaf(order, start), median_split(centroids, order));
    let (left, right) = order.split_at_mut(mid);
    let (left, right) = rayon::join(|| split(centroids, left, start), || split(centroids, right, start + mid));
    let mut nodes = Vec::with_capacity(1 + left.len() + right.len());
    let right_root = (1 + left.len()) as u32;
    nodes.push(Node { right: right_root, ..me });
    for (offset, part) in [(1, left), (right_root, right)] {
        nodes.extend(part.into_iter().map(|n| if n.is_leaf() { n } else { Node { right: n.right + offset, ..n } }));
    }
    nodes
}

fn split_serial(centroids: &[DVec3], order: &mut [u32], start: usize, nodes: &mut Vec<Node>) {
    let me = nodes.len();
    nodes.push(leaf(order, start));
    if order.len() <= LEAF_SIZE {
        return;
    }
    let mid = median_split(centroids, order);
    let (left, right) = order.split_at_mut(mid);
    split_serial(centroids, left, start, nodes);
    nodes[me].right = nodes.len() as u32;
    split_serial(centroids, right, start + mid, nodes);
}

/// A node over `order` with its bounds still to be set (and, for an internal node, its right child).
fn leaf(order: &[u32], start: usize) -> Node {
    Node { bounds: Aabb::EMPTY, start: start as u32, end: (start + order.len()) as u32, right: 0 }
}

/// Partitions `order` at its median centroid along the centroids' longest axis; returns the cut.
fn median_split(centroids: &[DVec3], order: &mut [u32]) -> usize {
    let spread = order.iter().fold(Aabb::EMPTY, |b, &i| b.grow(centroids[i as usize])).extent();
    let axis = if spread.x >= spread.y && spread.x >= spread.z { 0 } else if spread.y >= spread.z { 1 } else { 2 };
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| centroids[a as usize][axis].total_cmp(&centroids[b as usize][axis]));
    mid
}
