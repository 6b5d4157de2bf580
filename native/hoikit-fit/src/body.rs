//! Fitting a body model to mocap markers (MoSh++-style, thesis §2.4.4): Stage I per subject
//! (shape, marker placement, a few frames' poses), then Stage II per frame.
use std::time::Instant;

use hoikit_core::BodyModel;

use crate::limits::Limits;
use crate::markers::{segment_groups, MarkerSpec, Placement};
use crate::rig::{Rig, NONE};
use crate::setup::{joint_rig, marker_rig, Body, RigSpec};
use crate::subject::{fit_subject, SubjectOptions, SubjectReport, Targets};
use crate::track::{track, Motion, Observations, TrackOptions};
use crate::{invalid, FitError, Progress};

/// Which joints are solved.
#[derive(Clone, Debug, Default)]
pub enum JointSet {
    /// The root and every joint whose subtree carries enough marker weight (body-only when the
    /// layout has no hand markers).
    #[default]
    Observed,
    /// Exactly these joints (the root is always solved).
    Only(Vec<usize>),
}

#[derive(Clone, Debug)]
pub struct BodyFitOptions {
    /// Starting (or, with `subject.fit_shape` off, known) betas.
    pub betas: Vec<f64>,
    /// How many betas Stage I solves (capped by the model's).
    pub num_betas: usize,
    pub joints: JointSet,
    /// Solve expression coefficients: None = when markers sit on skin the expressions move.
    pub expression: Option<bool>,
    pub correctives: bool,
    /// Run Stage I (shape and/or placement); off = use `betas` and the layout's placements.
    pub stage1: bool,
    pub subject: SubjectOptions,
    pub track: TrackOptions,
}

impl Default for BodyFitOptions {
    fn default() -> Self {
        BodyFitOptions {
            betas: vec![],
            num_betas: 16,
            joints: JointSet::Observed,
            expression: None,
            correctives: true,
            stage1: true,
            subject: SubjectOptions::default(),
            track: TrackOptions::default(),
        }
    }
}

#[derive(Clone, Debug)]
pub struct BodyFit {
    pub betas: Vec<f64>,
    pub placements: Vec<Placement>,
    pub motion: Motion,
    pub active_joints: Vec<usize>,
    pub stage1: Option<SubjectReport>,
    pub stage1_seconds: f64,
    pub stage2_seconds: f64,
}

/// A joint is observed when the markers' skinning weight on its subtree adds up to this (a
/// marker on the skin between two joints carries half its weight to each).
const OBSERVED_WEIGHT: f64 = 0.75;
/// A marker the expressions move this much per unit coefficient (m) observes them; expressions
/// are solved when there are at least as many such markers as coefficients.
const EXPRESSION_MOVES: f64 = 1e-3;

/// Each joint's own share of the skinning weight of targets `which` (what rides that joint itself).
fn own_weights(rig: &Rig, which: impl Fn(usize) -> bool) -> Vec<f64> {
    let mut w = vec![0.0; rig.num_joints()];
    for (_, t) in rig.targets.iter().enumerate().filter(|(m, _)| which(*m)) {
        for (p, c) in &t.points {
            p.infl.iter().for_each(|&(k, x)| w[k] += x * c.abs());
        }
    }
    w
}

/// The chain prior's pairs for these targets: joints their own targets barely observe, and
/// joints that carry the landmarks of one rigid layout segment (a thorax marked by C7, CLAV,
/// STRN and T10 moves spine2 and spine3 as one).
fn chain_pairs(limits: &mut Limits, rig: &Rig, placements: &[Placement]) {
    let own = own_weights(rig, |_| true);
    let carried: Vec<Vec<f64>> =
        segment_groups(placements).iter().map(|group| own_weights(rig, |m| group.contains(&m))).collect();
    limits.keep_chains(|a, b| {
        own[a].min(own[b]) < CHAIN_OBSERVED || carried.iter().any(|w| w[a].min(w[b]) >= SEGMENT_CARRIES)
    });
}

/// A joint whose own targets weigh less than this (markers' worth of skinning weight) is not
/// observed by itself: the chain prior ties it to its neighbours. Where every joint carries its
/// own markers, they say how a bend is shared, and the prior would only bias it.
const CHAIN_OBSERVED: f64 = 0.5;
/// A joint carries a segment when the segment's landmarks put this much skinning weight on it.
const SEGMENT_CARRIES: f64 = 0.1;

/// The root plus the joints whose subtree carries marker weight (`own`: per joint, the weight
/// riding it itself).
fn observed_joints(rig: &Rig, own: &[f64]) -> Vec<usize> {
    let mut w = vec![0.0; rig.num_joints()];
    for (k, &x) in own.iter().enumerate() {
        let mut j = k;
        while j != NONE {
            w[j] += x;
            j = rig.parents[j];
        }
    }
    (0..w.len()).filter(|&j| rig.parents[j] == NONE || w[j] >= OBSERVED_WEIGHT).collect()
}

fn wants_expression(body: &Body, placements: &[Placement]) -> bool {
    let m = body.model;
    let v3 = m.v_template.len();
    let moved = |v: u32| {
        (0..m.num_expression)
            .any(|e| (0..3).any(|c| m.exprdirs[e * v3 + v as usize * 3 + c].abs() as f64 > EXPRESSION_MOVES))
    };
    m.num_expression > 0
        && placements.iter().filter(|p| p.vertices.iter().any(|&v| moved(v))).count() >= m.num_expression
}

fn check_observations(obs: &Observations, model: &BodyModel) -> Result<(), FitError> {
    if obs.frames == 0 {
        return invalid("no frames to fit");
    }
    let big = obs.data.iter().filter(|x| x.is_finite()).any(|x| x.abs() > 1e4);
    if big {
        return invalid(format!("marker coordinates beyond 10 km: not metres in model coordinates ({})", model.name()));
    }
    Ok(())
}

/// The rig spec (shape count, expression, correctives, solved joints) for these markers, and the
/// rig of all joints it was chosen on (for the chain prior's pairs).
fn rig_spec(body: &Body, opts: &BodyFitOptions, targets: &Targets, betas: &[f64]) -> Result<(RigSpec, Rig), FitError> {
    let m = body.model;
    let num_expr = match (opts.expression, targets) {
        (Some(true), _) => m.num_expression,
        (None, Targets::Markers(p)) if wants_expression(body, p) => m.num_expression,
        _ => 0,
    };
    let num_shape = if opts.stage1 && opts.subject.fit_shape { opts.num_betas.min(m.num_betas) } else { 0 };
    let mut spec =
        RigSpec { num_shape, num_expr, correctives: opts.correctives, active: (0..m.num_joints()).collect() };
    let probe = match targets {
        Targets::Markers(p) => marker_rig(body, &spec, betas, p, false),
        Targets::Joints(ids) => joint_rig(body, &spec, betas, ids),
    };
    spec.active = match &opts.joints {
        JointSet::Observed => observed_joints(&probe, &own_weights(&probe, |_| true)),
        JointSet::Only(js) => {
            if let Some(&j) = js.iter().find(|&&j| j >= m.num_joints()) {
                return invalid(format!("joint {j} is past the model's {} joints", m.num_joints()));
            }
            let mut a = js.clone();
            a.push(0);
            a.sort_unstable();
            a.dedup();
            a
        }
    };
    Ok((spec, probe))
}

/// Stage I then Stage II. `obs` holds one target per spec, in model coordinates (metres).
pub fn fit_body(
    model: &BodyModel,
    obs: Observations,
    specs: &[MarkerSpec],
    opts: &BodyFitOptions,
    progress: &Progress,
) -> Result<BodyFit, FitError> {
    if obs.targets != specs.len() {
        return invalid(format!("{} marker columns for {} layout markers", obs.targets, specs.len()));
    }
    let placements = specs.iter().map(|s| Placement::from_spec(s, model)).collect::<Result<Vec<_>, _>>()?;
    fit(model, obs, Targets::Markers(&placements), opts, progress)
}

/// The same solver fitted to joint positions: target i is model joint `joints[i]` (BVH
/// skeletons, C3D joint centres). Stage I solves only the shape; residuals are per joint.
pub fn fit_joints(
    model: &BodyModel,
    obs: Observations,
    joints: &[usize],
    opts: &BodyFitOptions,
    progress: &Progress,
) -> Result<BodyFit, FitError> {
    if obs.targets != joints.len() {
        return invalid(format!("{} target columns for {} mapped joints", obs.targets, joints.len()));
    }
    if let Some(&j) = joints.iter().find(|&&j| j >= model.num_joints()) {
        return invalid(format!("joint {j} is past the model's {} joints", model.num_joints()));
    }
    let opts =
        BodyFitOptions { subject: SubjectOptions { fit_placement: false, ..opts.subject.clone() }, ..opts.clone() };
    fit(model, obs, Targets::Joints(joints), &opts, progress)
}

fn fit(
    model: &BodyModel,
    obs: Observations,
    targets: Targets,
    opts: &BodyFitOptions,
    progress: &Progress,
) -> Result<BodyFit, FitError> {
    check_observations(&obs, model)?;
    if opts.betas.len() > model.num_betas || opts.betas.iter().any(|b| !b.is_finite()) {
        return invalid(format!(
            "{} betas given, {} has {} (all must be finite)",
            opts.betas.len(),
            model.name(),
            model.num_betas
        ));
    }
    let body = Body::new(model);
    let mut betas = opts.betas.clone();
    let (spec, probe) = rig_spec(&body, opts, &targets, &betas)?;
    let mut limits = Limits::new(&model.joint_names, &body.parents, &body.joints(&betas));
    chain_pairs(&mut limits, &probe, if let Targets::Markers(p) = targets { p } else { &[] });
    // Stage II's frames count from the start, so the progress a watcher sees never goes back.
    progress.add_total(obs.frames);
    let t0 = Instant::now();
    let (mut seeds, mut report) = (vec![], None);
    let mut placements = match targets {
        Targets::Markers(p) => p.to_vec(),
        Targets::Joints(_) => vec![],
    };
    let sopts = SubjectOptions { fit_shape: opts.subject.fit_shape && spec.num_shape > 0, ..opts.subject.clone() };
    if opts.stage1 && (sopts.fit_shape || sopts.fit_placement) {
        let t = match targets {
            Targets::Markers(_) => Targets::Markers(&placements),
            Targets::Joints(ids) => Targets::Joints(ids),
        };
        let subject = fit_subject(&body, obs, t, &betas, &spec, &limits, &sopts, progress)?;
        (betas, seeds, report) = (subject.betas, subject.poses, Some(subject.report));
        if !subject.placements.is_empty() {
            placements = subject.placements;
        }
    }
    let stage1_seconds = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let track_spec = RigSpec { num_shape: 0, ..spec.clone() };
    let rig = match targets {
        Targets::Markers(_) => marker_rig(&body, &track_spec, &betas, &placements, false),
        Targets::Joints(ids) => joint_rig(&body, &track_spec, &betas, ids),
    };
    let motion = track(&rig, &limits, obs, &seeds, &opts.track, progress)?;
    Ok(BodyFit {
        betas,
        placements,
        motion,
        active_joints: spec.active,
        stage1: report,
        stage1_seconds,
        stage2_seconds: t1.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Joint targets ride their parents: at j2 and j6 they observe spine1, at j3 spine2.
    #[test]
    fn chain_pairs_tie_joints_unobserved_or_sharing_a_segment() {
        let mut model = tube(4);
        for (j, n) in [(0, "pelvis"), (1, "spine1"), (2, "spine2"), (3, "spine3")] {
            model.joint_names[j] = n.to_string();
        }
        let body = Body::new(&model);
        let spec = RigSpec { num_shape: 0, num_expr: 0, correctives: false, active: (0..7).collect() };
        let rig = joint_rig(&body, &spec, &[], &[2, 6, 3, 3]);
        let limits = || Limits::new(&model.joint_names, &body.parents, &body.joints(&[]));
        let mut l = limits();
        chain_pairs(&mut l, &rig, &[]);
        assert_eq!(l.chains, vec![(2, 3)], "spine3 carries nothing of its own: tied to spine2");
        let pl = |segment| Placement { face: None, vertices: [0; 3], bary: [1.0, 0.0, 0.0], offset_m: 0.0, segment, free: false };
        let mut l = limits();
        chain_pairs(&mut l, &rig, &[pl(Some(0)), pl(None), pl(Some(0)), pl(None)]);
        assert_eq!(l.chains, vec![(1, 2), (2, 3)], "one segment's landmarks ride spine1 and spine2");
    }
    use crate::surface::Surface;
    use crate::testmodel::{tube, Rng};
    use glam::DVec3;
    use hoikit_core::lbs::{forward, Coeffs, ForwardInput, ForwardPlan};
    use hoikit_core::rotation::aa_to_mat;

    struct Capture {
        verts: Vec<f32>,
        joints: Vec<f32>,
        markers: Vec<f32>,
    }

    /// Posed meshes of a smooth random motion and markers on them (posed vertex normals).
    fn capture(model: &BodyModel, betas: &[f32], vertices: &[u32], offset: f32, frames: usize, seed: u64) -> Capture {
        let (nj, v3) = (model.num_joints(), model.v_template.len());
        let mut rng = Rng::new(seed);
        let phase: Vec<f64> = (0..nj * 6).map(|_| rng.next() * 3.0).collect();
        let mut poses = Vec::new();
        for f in 0..frames {
            let t = f as f64 / 30.0;
            for k in 0..nj * 3 {
                poses.push((0.45 * (t * (1.0 + phase[2 * k].abs()) + phase[2 * k + 1]).sin()) as f32);
            }
        }
        let rot: Vec<_> = poses.chunks_exact(3).map(|c| aa_to_mat([c[0], c[1], c[2]])).collect();
        let transl: Vec<f32> = (0..frames).flat_map(|f| [0.01 * f as f32, 0.0, -0.005 * f as f32]).collect();
        let input = ForwardInput {
            rotmats: &rot,
            betas: Coeffs::Shared(betas),
            expression: Coeffs::None,
            transl: Coeffs::PerFrame { data: &transl, width: 3 },
            correctives: true,
        };
        let (mut verts, mut joints) = (vec![0f32; frames * v3], vec![0f32; frames * nj * 3]);
        forward(model, &ForwardPlan::new(model), &input, &mut verts, &mut joints).unwrap();
        let surface = Surface::new(model.num_vertices(), &model.faces);
        let mut markers = Vec::new();
        for fv in verts.chunks_exact(v3) {
            for &v in vertices {
                let p = crate::surface::vertex(fv, v) + surface.vertex_normal(fv, v) * offset as f64;
                markers.extend(p.as_vec3().to_array());
            }
        }
        Capture { verts, joints, markers }
    }

    fn v2v(model: &BodyModel, fit: &BodyFit, truth: &Capture) -> f64 {
        let frames = fit.motion.frames;
        let rot: Vec<_> = fit.motion.poses.chunks_exact(3).map(|c| aa_to_mat([c[0], c[1], c[2]])).collect();
        let betas: Vec<f32> = fit.betas.iter().map(|&b| b as f32).collect();
        let input = ForwardInput {
            rotmats: &rot,
            betas: Coeffs::Shared(&betas),
            expression: Coeffs::None,
            transl: Coeffs::PerFrame { data: &fit.motion.transl, width: 3 },
            correctives: true,
        };
        let (mut verts, mut joints) = (vec![0f32; truth.verts.len()], vec![0f32; frames * model.num_joints() * 3]);
        forward(model, &ForwardPlan::new(model), &input, &mut verts, &mut joints).unwrap();
        let d: f64 = verts
            .chunks_exact(3)
            .zip(truth.verts.chunks_exact(3))
            .map(|(a, b)| (0..3).map(|c| (a[c] - b[c]).powi(2) as f64).sum::<f64>().sqrt())
            .sum();
        d / (verts.len() / 3) as f64
    }

    #[test]
    fn stage2_recovers_a_known_motion() {
        let model = tube(5);
        let markers: Vec<u32> = (0..model.num_vertices() as u32).step_by(3).collect();
        let truth = capture(&model, &[], &markers, 0.0, 40, 1);
        let specs: Vec<MarkerSpec> = markers
            .iter()
            .map(|&v| MarkerSpec { label: format!("m{v}"), vertex: v, offset_m: 0.0, face: None, segment: None, free: false })
            .collect();
        let obs = Observations::new(&truth.markers, specs.len()).unwrap();
        let opts = BodyFitOptions { stage1: false, ..Default::default() };
        let fit = fit_body(&model, obs, &specs, &opts, &Progress::new()).unwrap();
        let worst = fit.motion.residuals.iter().fold(0f32, |m, &x| m.max(x));
        let err = v2v(&model, &fit, &truth);
        // priors and smoothness bias a noise-free fit by a fraction of a millimetre
        assert!(worst < 5e-4, "worst residual {worst}");
        assert!(err < 2e-4, "v2v {err}");
    }

    #[test]
    fn stage1_recovers_shape_and_placement() {
        let model = tube(5);
        let surface = Surface::new(model.num_vertices(), &model.faces);
        let markers: Vec<u32> = (0..model.num_vertices() as u32).filter(|v| v % 4 == 1).collect();
        let betas = [0.8f32, -0.5, 0.4];
        let truth = capture(&model, &betas, &markers, 0.0095, 60, 2);
        let mut rng = Rng::new(9);
        // Guesses 30 % of the way to a 1-ring neighbour (this tube's faces are 8-10 cm wide).
        let specs: Vec<MarkerSpec> = markers
            .iter()
            .map(|&v| {
                let faces = surface.faces_of(v);
                let f = faces[((rng.next() + 1.0) * 0.5 * faces.len() as f64) as usize % faces.len()];
                let bary = model.faces[f as usize].map(|u| if u == v { 0.7 } else { 0.15 });
                MarkerSpec { label: format!("m{v}"), vertex: v, offset_m: 0.0095, face: Some((f, bary)), segment: None, free: false }
            })
            .collect();
        let obs = Observations::new(&truth.markers, specs.len()).unwrap();
        let fit = fit_body(&model, obs, &specs, &BodyFitOptions::default(), &Progress::new()).unwrap();
        let body = Body::new(&model);
        let real = betas.map(|b| b as f64);
        let truth_pl = |v: u32| Placement { face: None, vertices: [v; 3], bary: [1.0, 0.0, 0.0], offset_m: 0.0095, segment: None, free: false };
        let err: Vec<DVec3> = fit
            .placements
            .iter()
            .zip(&markers)
            .map(|(pl, &v)| body.rest_position(&fit.betas, pl) - body.rest_position(&real, &truth_pl(v)))
            .collect();
        // a translation of the whole rest body is invisible in the data
        let mean = err.iter().sum::<DVec3>() / err.len() as f64;
        let place = err.iter().map(|e| (*e - mean).length()).sum::<f64>() / err.len() as f64;
        let err = v2v(&model, &fit, &truth);
        let db = fit.betas.iter().zip(betas).map(|(a, b)| (a - b as f64).abs()).fold(0.0, f64::max);
        assert!(place < 1e-3, "placement error {place}");
        assert!(err < 1e-3, "v2v {err}");
        assert!(db < 0.03, "betas {:?} vs {betas:?}", fit.betas);
    }

    #[test]
    fn joint_targets_recover_shape_and_motion() {
        let model = tube(5);
        let betas = [0.6f32, 0.3, -0.4];
        let truth = capture(&model, &betas, &[0], 0.0, 30, 3);
        // joints of the truth: rerun the forward pass for the joints
        let (nj, frames) = (model.num_joints(), 30);
        let ids: Vec<usize> = (0..nj).collect();
        let obs = Observations::new(&truth.joints, nj).unwrap();
        let fit = fit_joints(&model, obs, &ids, &BodyFitOptions::default(), &Progress::new()).unwrap();
        let worst = fit.motion.residuals.iter().fold(0f32, |m, &x| m.max(x));
        let db: f64 = fit.betas.iter().zip(betas).map(|(a, b)| (a - b as f64).abs()).fold(0.0, f64::max);
        assert!(worst < 2e-3, "worst joint error {worst}");
        assert!(db < 0.1, "betas {:?}", fit.betas);
        assert_eq!(fit.motion.frames, frames);
    }
}
