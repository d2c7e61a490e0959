//! The immutable [`Model`]: topology, joint models, placements, inertias, frames and gravity.

use crate::error::{ModelError, close_names};
use crate::spatial::{Force, Inertia, Mat3, Motion, Se3, Vec3};

/// Index of a joint (and of the body it moves). `0` is the universe (fixed world body).
pub type JointIndex = usize;
/// Index into [`Model::frames`].
pub type FrameIndex = usize;

/// How a joint moves its child body relative to the joint frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointModel {
    /// The fixed world body (index 0 only).
    Universe,
    /// Rotation by `q` rad about a unit axis in the joint frame (URDF `revolute` and `continuous`).
    Revolute {
        /// Unit axis in the joint frame.
        axis: Vec3,
        /// Which of x/y/z the axis is, if any (fast path).
        aligned: AxisAlignment,
    },
    /// Translation by `q` m along a unit axis in the joint frame.
    Prismatic {
        /// Unit axis in the joint frame.
        axis: Vec3,
    },
}

/// Whether a revolute axis is a coordinate axis (±x, ±y, ±z use cheaper rotation code).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AxisAlignment {
    /// `+x`.
    X,
    /// `+y`.
    Y,
    /// `+z`.
    Z,
    /// Any other direction.
    General,
}

impl JointModel {
    /// A revolute joint about `axis` (normalised here).
    #[must_use]
    pub fn revolute(axis: Vec3) -> Self {
        let axis = axis.normalize();
        let aligned = if axis == Vec3::x() {
            AxisAlignment::X
        } else if axis == Vec3::y() {
            AxisAlignment::Y
        } else if axis == Vec3::z() {
            AxisAlignment::Z
        } else {
            AxisAlignment::General
        };
        JointModel::Revolute { axis, aligned }
    }

    /// A prismatic joint along `axis` (normalised here).
    #[must_use]
    pub fn prismatic(axis: Vec3) -> Self {
        JointModel::Prismatic { axis: axis.normalize() }
    }

    /// Joint transform `J(q)` from the joint frame at `q` to the joint frame at zero.
    #[inline]
    #[must_use]
    pub fn transform(&self, q: f64) -> Se3 {
        match *self {
            JointModel::Universe => Se3::IDENTITY,
            JointModel::Revolute { axis, aligned } => {
                let (s, c) = q.sin_cos();
                let rotation = match aligned {
                    AxisAlignment::X => Mat3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c),
                    AxisAlignment::Y => Mat3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c),
                    AxisAlignment::Z => Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
                    AxisAlignment::General => {
                        let k = crate::spatial::skew(&axis);
                        Mat3::identity() * c + k * s + axis * axis.transpose() * (1.0 - c)
                    }
                };
                Se3 { rotation, translation: Vec3::zeros() }
            }
            JointModel::Prismatic { axis } => Se3 { rotation: Mat3::identity(), translation: axis * q },
        }
    }

    /// `placement * J(q)`, specialised so that coordinate axes cost less than a 3×3 product.
    #[inline]
    #[must_use]
    pub fn placed_transform(&self, placement: &Se3, q: f64) -> Se3 {
        match *self {
            JointModel::Revolute { aligned: AxisAlignment::Z, .. } => {
                let (s, c) = q.sin_cos();
                let r = &placement.rotation;
                let c0 = r.column(0).into_owned();
                let c1 = r.column(1).into_owned();
                let rotation = Mat3::from_columns(&[c0 * c + c1 * s, c1 * c - c0 * s, r.column(2).into_owned()]);
                Se3 { rotation, translation: placement.translation }
            }
            JointModel::Revolute { aligned: AxisAlignment::X, .. } => {
                let (s, c) = q.sin_cos();
                let r = &placement.rotation;
                let c1 = r.column(1).into_owned();
                let c2 = r.column(2).into_owned();
                let rotation = Mat3::from_columns(&[r.column(0).into_owned(), c1 * c + c2 * s, c2 * c - c1 * s]);
                Se3 { rotation, translation: placement.translation }
            }
            JointModel::Revolute { aligned: AxisAlignment::Y, .. } => {
                let (s, c) = q.sin_cos();
                let r = &placement.rotation;
                let c0 = r.column(0).into_owned();
                let c2 = r.column(2).into_owned();
                let rotation = Mat3::from_columns(&[c0 * c - c2 * s, r.column(1).into_owned(), c2 * c + c0 * s]);
                Se3 { rotation, translation: placement.translation }
            }
            _ => placement.compose(&self.transform(q)),
        }
    }

    /// Motion subspace times a joint velocity: `S q̇` (in the joint frame).
    #[inline]
    #[must_use]
    pub fn motion(&self, qd: f64) -> Motion {
        match *self {
            JointModel::Universe => Motion::ZERO,
            JointModel::Revolute { axis, .. } => Motion { angular: axis * qd, linear: Vec3::zeros() },
            JointModel::Prismatic { axis } => Motion { angular: Vec3::zeros(), linear: axis * qd },
        }
    }

    /// `Sᵀ f`: the generalized force a spatial force exerts on this joint.
    #[inline]
    #[must_use]
    pub fn project(&self, f: &Force) -> f64 {
        match *self {
            JointModel::Universe => 0.0,
            JointModel::Revolute { axis, .. } => axis.dot(&f.angular),
            JointModel::Prismatic { axis } => axis.dot(&f.linear),
        }
    }

    /// Short name (`revolute`, `prismatic`).
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            JointModel::Universe => "universe",
            JointModel::Revolute { .. } => "revolute",
            JointModel::Prismatic { .. } => "prismatic",
        }
    }
}

/// What a frame stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameKind {
    /// The root link (world).
    Root,
    /// The child link of a movable joint (its frame is the joint frame).
    Body,
    /// A link attached by fixed joints (IMU, marker, …), merged into a body.
    Fixed,
}

/// A named frame rigidly attached to a joint's body.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Link name.
    pub name: String,
    /// Body (joint) the frame moves with.
    pub parent_joint: JointIndex,
    /// `joint_M_frame`.
    pub placement: Se3,
    /// What the frame is.
    pub kind: FrameKind,
}

/// Immutable multibody model (Pinocchio's `Model`): arrays indexed by joint, index 0 = universe.
#[derive(Clone, Debug)]
pub struct Model {
    /// Model (robot) name.
    pub name: String,
    /// Number of configuration variables.
    pub nq: usize,
    /// Number of velocity variables.
    pub nv: usize,
    /// Joint names, `[0] = "universe"`.
    pub joint_names: Vec<String>,
    /// Joint models, `[0] = Universe`.
    pub joints: Vec<JointModel>,
    /// Parent joint of each joint (`parents[0] = 0`); `parents[i] < i`.
    pub parents: Vec<JointIndex>,
    /// `parent_M_joint` at `q = 0`.
    pub joint_placements: Vec<Se3>,
    /// Body inertia in the joint frame (fixed children merged in).
    pub inertias: Vec<Inertia>,
    /// First configuration index of each joint.
    pub idx_q: Vec<usize>,
    /// First velocity index of each joint.
    pub idx_v: Vec<usize>,
    /// Lower position limits (rad or m), per configuration variable.
    pub lower_limits: Vec<f64>,
    /// Upper position limits.
    pub upper_limits: Vec<f64>,
    /// Velocity limits (rad/s or m/s), per velocity variable.
    pub velocity_limits: Vec<f64>,
    /// Effort limits (N m or N).
    pub effort_limits: Vec<f64>,
    /// Viscous damping from URDF `<dynamics damping>` (N m s/rad). Not applied by the rigid-body algorithms.
    pub damping: Vec<f64>,
    /// Coulomb friction from URDF `<dynamics friction>` (N m). Not applied by the rigid-body algorithms.
    pub friction: Vec<f64>,
    /// All frames (every URDF link).
    pub frames: Vec<Frame>,
    /// Gravity in the world frame, m/s². URDF cannot store it: set it for your data.
    pub gravity: Vec3,
    /// For each joint, its ancestors and itself, root first (joint 0 excluded).
    pub supports: Vec<Vec<JointIndex>>,
    /// Non-fatal findings of the loader (e.g. inertias violating the triangle inequality).
    pub warnings: Vec<String>,
}

impl Model {
    /// Number of joints including the universe.
    #[must_use]
    pub fn njoints(&self) -> usize {
        self.joints.len()
    }

    /// Index of the movable joint called `name`.
    pub fn joint_id(&self, name: &str) -> Result<JointIndex, ModelError> {
        self.joint_names.iter().skip(1).position(|n| n == name).map(|i| i + 1).ok_or_else(|| ModelError::UnknownJoint {
            name: name.to_string(),
            candidates: close_names(name, self.joint_names.iter().skip(1).map(String::as_str)),
        })
    }

    /// Index of the frame called `name`.
    pub fn frame_id(&self, name: &str) -> Result<FrameIndex, ModelError> {
        self.frames.iter().position(|f| f.name == name).ok_or_else(|| ModelError::UnknownFrame {
            name: name.to_string(),
            candidates: close_names(name, self.frames.iter().map(|f| f.name.as_str())),
        })
    }

    /// Names of the velocity variables in state order (one per movable 1-DoF joint).
    #[must_use]
    pub fn velocity_names(&self) -> Vec<String> {
        self.joint_names.iter().skip(1).cloned().collect()
    }

    /// Total mass, kg.
    #[must_use]
    pub fn total_mass(&self) -> f64 {
        self.inertias.iter().map(|y| y.mass).sum()
    }

    /// Replaces gravity (world frame, m/s²).
    #[must_use]
    pub fn with_gravity(mut self, gravity: Vec3) -> Self {
        self.gravity = gravity;
        self
    }

    /// Human-readable summary: joints, bodies, frames.
    #[must_use]
    pub fn summary(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "model '{}': {} movable joints (nq = {}, nv = {}), {} frames, total mass {:.4} kg, gravity [{}, {}, {}] m/s^2",
            self.name,
            self.njoints() - 1,
            self.nq,
            self.nv,
            self.frames.len(),
            self.total_mass(),
            self.gravity.x,
            self.gravity.y,
            self.gravity.z
        );
        for i in 1..self.njoints() {
            let y = &self.inertias[i];
            let c = y.com();
            let axis = match self.joints[i] {
                JointModel::Revolute { axis, .. } | JointModel::Prismatic { axis } => axis,
                JointModel::Universe => Vec3::zeros(),
            };
            let _ = writeln!(
                s,
                "  [{i}] {:<16} {:<9} parent {:<16} axis [{:+.3} {:+.3} {:+.3}]  limits [{:+.3}, {:+.3}]  body mass {:.4} kg, com [{:+.4} {:+.4} {:+.4}] m",
                self.joint_names[i],
                self.joints[i].kind(),
                self.joint_names[self.parents[i]],
                axis.x,
                axis.y,
                axis.z,
                self.lower_limits[self.idx_q[i]],
                self.upper_limits[self.idx_q[i]],
                y.mass,
                c.x,
                c.y,
                c.z
            );
        }
        let fixed: Vec<&str> =
            self.frames.iter().filter(|f| f.kind == FrameKind::Fixed).map(|f| f.name.as_str()).collect();
        let _ = writeln!(s, "  fixed frames ({}): {}", fixed.len(), fixed.join(", "));
        s
    }
}

/// Builds a [`Model`] joint by joint (used by the URDF loader and by tests that need a model in code).
#[derive(Debug)]
pub struct ModelBuilder {
    model: Model,
}

/// Limits and passive parameters of a joint added with [`ModelBuilder::add_joint`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointParams {
    /// Lower position limit.
    pub lower: f64,
    /// Upper position limit.
    pub upper: f64,
    /// Velocity limit.
    pub velocity: f64,
    /// Effort limit.
    pub effort: f64,
    /// Viscous damping.
    pub damping: f64,
    /// Coulomb friction.
    pub friction: f64,
}

impl Default for JointParams {
    fn default() -> Self {
        Self {
            lower: f64::NEG_INFINITY,
            upper: f64::INFINITY,
            velocity: f64::INFINITY,
            effort: f64::INFINITY,
            damping: 0.0,
            friction: 0.0,
        }
    }
}

impl ModelBuilder {
    /// Starts a model whose root link is called `root_name`.
    #[must_use]
    pub fn new(name: &str, root_name: &str) -> Self {
        Self {
            model: Model {
                name: name.to_string(),
                nq: 0,
                nv: 0,
                joint_names: vec!["universe".to_string()],
                joints: vec![JointModel::Universe],
                parents: vec![0],
                joint_placements: vec![Se3::IDENTITY],
                inertias: vec![Inertia::ZERO],
                idx_q: vec![0],
                idx_v: vec![0],
                lower_limits: vec![],
                upper_limits: vec![],
                velocity_limits: vec![],
                effort_limits: vec![],
                damping: vec![],
                friction: vec![],
                frames: vec![Frame {
                    name: root_name.to_string(),
                    parent_joint: 0,
                    placement: Se3::IDENTITY,
                    kind: FrameKind::Root,
                }],
                gravity: Vec3::new(0.0, 0.0, -9.81),
                supports: vec![vec![]],
                warnings: vec![],
            },
        }
    }

    /// Adds a movable joint under `parent` and the body (child link `body_name`) it moves; returns its index.
    pub fn add_joint(
        &mut self,
        parent: JointIndex,
        name: &str,
        joint: JointModel,
        placement: Se3,
        params: JointParams,
        body_name: &str,
    ) -> JointIndex {
        let m = &mut self.model;
        let id = m.joints.len();
        m.joint_names.push(name.to_string());
        m.joints.push(joint);
        m.parents.push(parent.min(id - 1));
        m.joint_placements.push(placement);
        m.inertias.push(Inertia::ZERO);
        m.idx_q.push(m.nq);
        m.idx_v.push(m.nv);
        m.nq += 1;
        m.nv += 1;
        m.lower_limits.push(params.lower);
        m.upper_limits.push(params.upper);
        m.velocity_limits.push(params.velocity);
        m.effort_limits.push(params.effort);
        m.damping.push(params.damping);
        m.friction.push(params.friction);
        let mut support = m.supports[parent.min(id - 1)].clone();
        support.push(id);
        m.supports.push(support);
        m.frames.push(Frame {
            name: body_name.to_string(),
            parent_joint: id,
            placement: Se3::IDENTITY,
            kind: FrameKind::Body,
        });
        id
    }

    /// Adds an inertia (expressed in `joint_M_link` coordinates of a link at `placement`) to a joint's body.
    pub fn add_inertia(&mut self, joint: JointIndex, placement: &Se3, inertia: &Inertia) {
        if let Some(y) = self.model.inertias.get_mut(joint) {
            *y += placement.act_inertia(inertia);
        }
    }

    /// Adds a fixed frame on `joint`'s body.
    pub fn add_frame(&mut self, name: &str, joint: JointIndex, placement: Se3) -> FrameIndex {
        self.model.frames.push(Frame {
            name: name.to_string(),
            parent_joint: joint,
            placement,
            kind: FrameKind::Fixed,
        });
        self.model.frames.len() - 1
    }

    /// Sets gravity (world frame, m/s²).
    pub fn gravity(&mut self, g: Vec3) -> &mut Self {
        self.model.gravity = g;
        self
    }

    /// Finishes the model.
    #[must_use]
    pub fn build(self) -> Model {
        self.model
    }
}
