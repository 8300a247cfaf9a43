//! The node hierarchy, keyframe tracks and their evaluation at a time; linear blend skinning.

use nalgebra::{Matrix4, Quaternion, UnitQuaternion, Vector3};

use super::accessor::{read_accessor, Buffers};
use super::{bad, label};
use crate::error::InputError;

/// A node's rest transform: a matrix, or translation, rotation and scale (which channels
/// replace one at a time).
#[derive(Clone, Copy)]
enum Local {
    Matrix(Matrix4<f64>),
    Trs { t: Vector3<f64>, r: UnitQuaternion<f64>, s: Vector3<f64> },
}

impl Local {
    fn matrix(&self) -> Matrix4<f64> {
        match *self {
            Local::Matrix(m) => m,
            Local::Trs { t, r, s } => {
                Matrix4::new_translation(&t) * r.to_homogeneous() * Matrix4::new_nonuniform_scaling(&s)
            }
        }
    }
}

/// The nodes: parents (checked to form a forest) and rest transforms; the morph weights'
/// node and defaults.
pub(crate) struct Scene {
    parent: Vec<Option<usize>>,
    rest: Vec<Local>,
    weights_node: Option<usize>,
    weights: Vec<f64>,
}

impl Scene {
    pub(crate) fn load(doc: &gltf::Document, _buffers: &Buffers) -> Result<Scene, InputError> {
        let count = doc.nodes().len();
        let mut parent = vec![None; count];
        let mut rest = Vec::with_capacity(count);
        for node in doc.nodes() {
            for child in node.children() {
                let c = child.index();
                if parent[c].is_some() || c == node.index() {
                    return Err(bad(format!("node {c} has more than one parent")));
                }
                parent[c] = Some(node.index());
            }
            rest.push(match node.transform() {
                gltf::scene::Transform::Matrix { matrix } => {
                    let m = Matrix4::from_fn(|r, c| matrix[c][r] as f64);
                    Local::Matrix(m)
                }
                gltf::scene::Transform::Decomposed { translation: t, rotation: r, scale: s } => Local::Trs {
                    t: Vector3::new(t[0] as f64, t[1] as f64, t[2] as f64),
                    r: quat(&[r[0] as f64, r[1] as f64, r[2] as f64, r[3] as f64]),
                    s: Vector3::new(s[0] as f64, s[1] as f64, s[2] as f64),
                },
            });
        }
        // A cycle would make world transforms loop: every chain of parents must end.
        for start in 0..count {
            let (mut at, mut steps) = (start, 0);
            while let Some(p) = parent[at] {
                at = p;
                steps += 1;
                if steps > count {
                    return Err(bad(format!("the node hierarchy has a cycle through node {start}")));
                }
            }
        }
        Ok(Scene { parent, rest, weights_node: None, weights: Vec::new() })
    }

    /// The node whose `weights` channels drive the mesh's `targets` morph targets, and the
    /// weights when no channel does (missing ones are 0).
    pub(crate) fn with_weights(mut self, node: Option<usize>, mut defaults: Vec<f64>, targets: usize) -> Scene {
        defaults.resize(targets, 0.0);
        self.weights_node = node;
        self.weights = defaults;
        self
    }

    /// Every node's local transform and the morph weights at time `t` of `anim`.
    pub(crate) fn pose<'a>(&'a self, anim: Option<&Animation>, t: f64) -> Pose<'a> {
        let mut local = self.rest.clone();
        let mut weights = self.weights.clone();
        for ch in anim.map(|a| a.channels.as_slice()).unwrap_or_default() {
            let v = ch.sample(t);
            match ch.path {
                Path::Weights => {
                    if Some(ch.node) == self.weights_node {
                        for (w, x) in weights.iter_mut().zip(&v) {
                            *w = *x;
                        }
                    }
                }
                path => {
                    let (mut tr, mut r, mut s) = match local[ch.node] {
                        Local::Trs { t, r, s } => (t, r, s),
                        // The specification forbids animating a node that has a matrix.
                        Local::Matrix(_) => continue,
                    };
                    match path {
                        Path::Translation => tr = Vector3::new(v[0], v[1], v[2]),
                        Path::Rotation => r = quat(&[v[0], v[1], v[2], v[3]]),
                        Path::Scale => s = Vector3::new(v[0], v[1], v[2]),
                        Path::Weights => {}
                    }
                    local[ch.node] = Local::Trs { t: tr, r, s };
                }
            }
        }
        Pose { scene: self, local, weights }
    }
}

/// The scene at one time.
pub(crate) struct Pose<'a> {
    scene: &'a Scene,
    local: Vec<Local>,
    weights: Vec<f64>,
}

impl Pose<'_> {
    pub(crate) fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The world transform of `node` (its ancestors' transforms, then its own).
    pub(crate) fn world(&self, node: usize) -> Matrix4<f64> {
        let mut m = self.local[node].matrix();
        let mut at = node;
        while let Some(p) = self.scene.parent[at] {
            m = self.local[p].matrix() * m;
            at = p;
        }
        m
    }
}

pub(crate) fn transform_points(m: &Matrix4<f64>, points: &mut [[f32; 3]]) {
    for p in points {
        let v = m * nalgebra::Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
        *p = [v.x as f32, v.y as f32, v.z as f32];
    }
}

/// A unit quaternion from glTF's (x, y, z, w); a zero one is the identity.
fn quat(v: &[f64; 4]) -> UnitQuaternion<f64> {
    let q = Quaternion::new(v[3], v[0], v[1], v[2]);
    if q.norm() > 0.0 && q.norm().is_finite() {
        UnitQuaternion::from_quaternion(q)
    } else {
        UnitQuaternion::identity()
    }
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Path {
    Translation,
    Rotation,
    Scale,
    Weights,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Interp {
    Step,
    Linear,
    Cubic,
}

/// One keyframe track: `width` values per key (3 times as many for cubic splines: in-tangent,
/// value, out-tangent).
struct Channel {
    node: usize,
    path: Path,
    interp: Interp,
    inputs: Vec<f64>,
    outputs: Vec<f64>,
    width: usize,
}

impl Channel {
    fn value(&self, key: usize) -> &[f64] {
        let at = if self.interp == Interp::Cubic { (3 * key + 1) * self.width } else { key * self.width };
        &self.outputs[at..at + self.width]
    }

    fn sample(&self, t: f64) -> Vec<f64> {
        let last = self.inputs.len() - 1;
        let k = self.inputs.partition_point(|&x| x <= t);
        let out = if k == 0 {
            self.value(0).to_vec()
        } else if k > last {
            self.value(last).to_vec()
        } else {
            let (a, b) = (k - 1, k);
            let dt = self.inputs[b] - self.inputs[a];
            let u = if dt > 0.0 { (t - self.inputs[a]) / dt } else { 0.0 };
            match self.interp {
                Interp::Step => self.value(a).to_vec(),
                Interp::Linear if self.path == Path::Rotation => {
                    let (qa, qb) = (self.value(a), self.value(b));
                    let qa = quat(&[qa[0], qa[1], qa[2], qa[3]]);
                    let qb = quat(&[qb[0], qb[1], qb[2], qb[3]]);
                    let q = qa.try_slerp(&qb, u, 1e-12).unwrap_or(qa);
                    vec![q.i, q.j, q.k, q.w]
                }
                Interp::Linear => self.value(a).iter().zip(self.value(b)).map(|(x, y)| x + u * (y - x)).collect(),
                Interp::Cubic => {
                    let w = self.width;
                    let (va, vb) = (self.value(a), self.value(b));
                    let out_a = &self.outputs[(3 * a + 2) * w..(3 * a + 3) * w];
                    let in_b = &self.outputs[3 * b * w..(3 * b + 1) * w];
                    let (u2, u3) = (u * u, u * u * u);
                    (0..w)
                        .map(|i| {
                            (2.0 * u3 - 3.0 * u2 + 1.0) * va[i]
                                + (u3 - 2.0 * u2 + u) * dt * out_a[i]
                                + (-2.0 * u3 + 3.0 * u2) * vb[i]
                                + (u3 - u2) * dt * in_b[i]
                        })
                        .collect()
                }
            }
        };
        if self.path == Path::Rotation {
            let q = quat(&[out[0], out[1], out[2], out[3]]);
            return vec![q.i, q.j, q.k, q.w];
        }
        out
    }
}

/// The tracks of one animation, checked.
pub(crate) struct Animation {
    pub(crate) label: String,
    channels: Vec<Channel>,
}

impl Animation {
    /// `targets`: the morph target count of the chosen primitive (weights tracks have that
    /// many values per key, when they drive it).
    pub(crate) fn load(a: &gltf::Animation, buffers: &Buffers, targets: usize) -> Result<Animation, InputError> {
        let label = label(a.index(), a.name());
        let mut channels = Vec::new();
        for ch in a.channels() {
            let what = format!("animation {label} channel {}", ch.index());
            let sampler = ch.sampler();
            let (_, inputs) = read_accessor(&sampler.input(), buffers, &format!("{what} input"))?;
            if !inputs.iter().all(|x| x.is_finite()) || inputs.windows(2).any(|w| w[1] < w[0]) {
                return Err(bad(format!("{what}: keyframe times are not finite and increasing")));
            }
            let (dims, outputs) = read_accessor(&sampler.output(), buffers, &format!("{what} output"))?;
            let path = match ch.target().property() {
                gltf::animation::Property::Translation => Path::Translation,
                gltf::animation::Property::Rotation => Path::Rotation,
                gltf::animation::Property::Scale => Path::Scale,
                gltf::animation::Property::MorphTargetWeights => Path::Weights,
            };
            let interp = match sampler.interpolation() {
                gltf::animation::Interpolation::Step => Interp::Step,
                gltf::animation::Interpolation::Linear => Interp::Linear,
                gltf::animation::Interpolation::CubicSpline => Interp::Cubic,
            };
            let per_key = if interp == Interp::Cubic { 3 } else { 1 };
            let keys = inputs.len();
            let width = match path {
                Path::Translation | Path::Scale => 3,
                Path::Rotation => 4,
                // Weights are scalars, `targets` of them per key for the node they drive.
                Path::Weights => outputs.len() / (keys * per_key).max(1),
            };
            let ok_dims = match path {
                Path::Weights => dims == 1,
                _ => dims == width,
            };
            if !ok_dims || outputs.len() != keys * per_key * width || width == 0 {
                return Err(bad(format!(
                    "{what}: {} output values for {keys} keyframes of {path:?} (expected {} per key)",
                    outputs.len(),
                    per_key * if path == Path::Weights { targets.max(1) } else { width }
                )));
            }
            if !outputs.iter().all(|x| x.is_finite()) {
                return Err(bad(format!("{what}: a keyframe value is not finite")));
            }
            channels.push(Channel { node: ch.target().node().index(), path, interp, inputs, outputs, width });
        }
        Ok(Animation { label, channels })
    }

    /// Every keyframe time of the animation, sorted, without repeats.
    pub(crate) fn keys(&self) -> Vec<f64> {
        let mut keys: Vec<f64> = self.channels.iter().flat_map(|c| c.inputs.iter().copied()).collect();
        keys.sort_by(f64::total_cmp);
        keys.dedup_by(|a, b| (*a - *b).abs() <= 1e-9);
        keys
    }
}

/// A skin bound to the chosen primitive: per-vertex joints and weights (set 0), the joints'
/// nodes and inverse bind matrices.
pub(crate) struct Skin {
    joints: Vec<[u16; 4]>,
    weights: Vec<[f32; 4]>,
    nodes: Vec<usize>,
    inverse_bind: Vec<Matrix4<f64>>,
}

impl Skin {
    pub(crate) fn load(skin: &gltf::Skin, prim: &gltf::Primitive, buffers: &Buffers, n: usize, where_: &str) -> Result<Skin, InputError> {
        let nodes: Vec<usize> = skin.joints().map(|j| j.index()).collect();
        let inverse_bind = match skin.inverse_bind_matrices() {
            Some(acc) => {
                let (dims, m) = read_accessor(&acc, buffers, &format!("skin {} inverseBindMatrices", skin.index()))?;
                if dims != 16 || m.len() != 16 * nodes.len() {
                    return Err(bad(format!("skin {}: {} inverse bind values for {} joints", skin.index(), m.len(), nodes.len())));
                }
                m.chunks_exact(16).map(Matrix4::from_column_slice).collect()
            }
            None => vec![Matrix4::identity(); nodes.len()],
        };
        let read4 = |sem: gltf::Semantic, name: &str| -> Result<Vec<[f64; 4]>, InputError> {
            let acc = prim.get(&sem).ok_or_else(|| bad(format!("{where_} is skinned but has no {name}")))?;
            let what = format!("{where_} {name}");
            let (dims, v) = read_accessor(&acc, buffers, &what)?;
            if dims != 4 || v.len() != 4 * n {
                return Err(bad(format!("{what}: {} values for {n} vertices of 4", v.len())));
            }
            Ok(v.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect())
        };
        let joints = read4(gltf::Semantic::Joints(0), "JOINTS_0")?;
        let weights = read4(gltf::Semantic::Weights(0), "WEIGHTS_0")?;
        let mut js = Vec::with_capacity(n);
        for (v, j) in joints.iter().enumerate() {
            if let Some(bad_j) = j.iter().find(|&&x| x as usize >= nodes.len()) {
                return Err(bad(format!("{where_} JOINTS_0: vertex {v} uses joint {bad_j}, the skin has {}", nodes.len())));
            }
            js.push(j.map(|x| x as u16));
        }
        let weights = weights.iter().map(|w| w.map(|x| x as f32)).collect();
        Ok(Skin { joints: js, weights, nodes, inverse_bind })
    }

    /// Linear blend skinning of `points` at `pose`.
    pub(crate) fn apply(&self, pose: &Pose, points: &mut [[f32; 3]]) {
        let joint: Vec<Matrix4<f64>> = self.nodes.iter().zip(&self.inverse_bind).map(|(&n, ib)| pose.world(n) * ib).collect();
        for ((p, j), w) in points.iter_mut().zip(&self.joints).zip(&self.weights) {
            let v = nalgebra::Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
            let mut acc = nalgebra::Vector4::zeros();
            for k in 0..4 {
                if w[k] != 0.0 {
                    acc += (joint[j[k] as usize] * v) * w[k] as f64;
                }
            }
            *p = [acc.x as f32, acc.y as f32, acc.z as f32];
        }
    }
}
