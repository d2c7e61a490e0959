//! Foxglove conventions: the estimates as the model's link poses and joint values, in Foxglove's
//! published message schemas, so `pipeline.mcap` opens in Foxglove's 3-D panel with the model moving and
//! the joints plottable by name.
//!
//! Per estimate (when the pipeline has an `[estimator]`, the recorder records `estimate` and
//! `[recorder] foxglove` is not `false`) the recorder writes
//!
//! * on [`TF_TOPIC`] (`/tf`) one `foxglove.FrameTransforms` message: one `foxglove.FrameTransform` per
//!   frame of the model ([`LinkPoses::links`]: every URDF link, every `.osim` body and offset frame,
//!   IMU and marker frames), `child_frame_id` = the frame's name, `parent_frame_id` = the link it hangs
//!   from ([`WORLD_FRAME`] `"world"` for the model's root link, which sits at the world origin; a root link
//!   that is itself called `world` is the world frame and gets no transform), `translation` in m and
//!   `rotation` as a unit quaternion (`w ≥ 0`) of `parent_M_child` at the estimate's `q`, `timestamp` =
//!   the estimate's `time_s` as `{sec, nsec}`;
//! * on [`JOINT_STATES_TOPIC`] (`/joint_states`) one `foxglove.JointStates` message: `timestamp` and one
//!   `foxglove.JointState` per joint (`name`, `position` rad or m, `velocity` rad/s or m/s, `effort` N m
//!   or N; a value that is not finite is left out, the fields are optional in the schema).
//!
//! Schema encoding `jsonschema`, message encoding `json`, schema names as Foxglove requires them
//! ([`FRAME_TRANSFORMS_SCHEMA`], [`JOINT_STATES_SCHEMA`]). Links whose parent is a movable joint's body
//! follow that joint (`parent_M_child = li_M_i` of forward kinematics); links merged into a body (URDF
//! fixed joints, `.osim` offset frames, IMU and marker frames) hang from that body with their constant
//! placement, so chaining the transforms from `world` gives `world_M_frame` of
//! [`kinefuse_model::frame_placement`].
//!
//! Nothing is allocated per estimate: [`LinkPoses`] owns a preallocated [`Data`] and the pose buffer, and
//! the JSON views ([`FrameTransformsJson`], [`JointStatesJson`]) borrow them while being serialised into the
//! recorder's reused text buffer.

use kinefuse_model::{Data, FrameKind, Mat3, Model, Se3, forward_kinematics};
use kinefuse_msgs::StateEstimate;
use serde::Serialize;
use serde::ser::{SerializeStruct, Serializer};
use serde_json::{Value, json};

/// Topic of the link poses.
pub const TF_TOPIC: &str = "/tf";
/// Topic of the joint values.
pub const JOINT_STATES_TOPIC: &str = "/joint_states";
/// The fixed frame the model's root link is placed in (Foxglove's 3-D panel: display frame `world`).
pub const WORLD_FRAME: &str = "world";
/// Foxglove's schema name of the link poses.
pub const FRAME_TRANSFORMS_SCHEMA: &str = "foxglove.FrameTransforms";
/// Foxglove's schema name of the joint values.
pub const JOINT_STATES_SCHEMA: &str = "foxglove.JointStates";

/// How a link sits in its parent link.
#[derive(Clone, Copy, Debug)]
enum Placement {
    /// Constant `parent_M_link`.
    Fixed(Se3),
    /// `parent_M_link = parent_M_body_parent⁻¹ · li_M_i(q) · joint_M_link` of movable joint `joint`.
    Joint {
        /// The movable joint (model index).
        joint: usize,
        /// `parentlink_M_parentjoint`: the inverse of the parent link's placement on its joint.
        parent_link_m_parent_joint: Se3,
        /// `joint_M_link`.
        joint_m_link: Se3,
    },
}

/// One frame of the model as a Foxglove frame.
#[derive(Clone, Debug)]
pub struct Link {
    /// `child_frame_id`: the model's frame (link) name.
    pub name: String,
    /// `parent_frame_id`: the link it hangs from, or [`WORLD_FRAME`].
    pub parent: String,
    placement: Placement,
}

/// Why an estimate gives no link poses.
#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    /// `q` does not have one value per model coordinate.
    #[error("q has {got} values, the model has nq = {nq}")]
    Length {
        /// Values given.
        got: usize,
        /// The model's nq.
        nq: usize,
    },
    /// A joint value is NaN or infinite (Foxglove needs finite poses).
    #[error("q of joint '{joint}' is {value} (not finite)")]
    NotFinite {
        /// Joint name.
        joint: String,
        /// The value.
        value: f64,
    },
}

/// The model, its preallocated [`Data`] and the current link poses.
#[derive(Debug)]
pub struct LinkPoses {
    model: Model,
    data: Data,
    joint_names: Vec<String>,
    links: Vec<Link>,
    /// `parent_M_link` per link at the last [`LinkPoses::update`].
    parent_m_link: Vec<Se3>,
    warnings: Vec<String>,
}

/// The frame that is the body of each joint (the root link for joint 0).
fn body_frames(model: &Model) -> Result<Vec<usize>, String> {
    let mut body = vec![usize::MAX; model.njoints()];
    for (f, frame) in model.frames.iter().enumerate() {
        let wanted = if frame.parent_joint == 0 { FrameKind::Root } else { FrameKind::Body };
        if frame.kind == wanted && body.get(frame.parent_joint) == Some(&usize::MAX) {
            body[frame.parent_joint] = f;
        }
    }
    match body.iter().position(|&f| f == usize::MAX) {
        Some(0) => Err(format!("model '{}': no root link", model.name)),
        Some(j) => Err(format!("model '{}': joint '{}' has no body link", model.name, model.joint_names[j])),
        None => Ok(body),
    }
}

impl LinkPoses {
    /// Links of `model` (one per frame, in the model's frame order) with their parents; the joint values'
    /// names are the model's joints (the estimator's state order). Frames that cannot be Foxglove frames
    /// are left out with a warning ([`LinkPoses::warnings`]): a second frame of the same name, a frame
    /// other than the root called [`WORLD_FRAME`].
    pub fn new(model: Model) -> Result<Self, String> {
        let body = body_frames(&model)?;
        let frames = &model.frames;
        let mut links: Vec<Link> = Vec::with_capacity(frames.len());
        let mut warnings = Vec::new();
        for (f, frame) in frames.iter().enumerate() {
            let j = frame.parent_joint;
            let (parent, placement) = if f == body[0] {
                if frame.name == WORLD_FRAME {
                    continue; // the root link is the world frame itself
                }
                (WORLD_FRAME.to_string(), Placement::Fixed(frame.placement))
            } else if f == body[j] {
                let pf = &frames[body[model.parents[j]]];
                let placement = Placement::Joint {
                    joint: j,
                    parent_link_m_parent_joint: pf.placement.inverse(),
                    joint_m_link: frame.placement,
                };
                (pf.name.clone(), placement)
            } else {
                let bf = &frames[body[j]];
                (bf.name.clone(), Placement::Fixed(bf.placement.inverse().compose(&frame.placement)))
            };
            if frame.name == WORLD_FRAME {
                warnings.push(format!("frame '{WORLD_FRAME}' (not the root link) left out of {TF_TOPIC}"));
            } else if links.iter().any(|l| l.name == frame.name) {
                warnings.push(format!("second frame named '{}' left out of {TF_TOPIC}", frame.name));
            } else {
                links.push(Link { name: frame.name.clone(), parent, placement });
            }
        }
        let parent_m_link = links
            .iter()
            .map(|l| match l.placement {
                Placement::Fixed(m) => m,
                Placement::Joint { .. } => Se3::IDENTITY,
            })
            .collect();
        let data = Data::new(&model);
        let joint_names = model.velocity_names();
        Ok(Self { model, data, joint_names, links, parent_m_link, warnings })
    }

    /// The links, in the order of their transforms.
    #[must_use]
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// `parent_M_link` per link at the last [`LinkPoses::update`].
    #[must_use]
    pub fn parent_m_link(&self) -> &[Se3] {
        &self.parent_m_link
    }

    /// Joint names, in the estimator's state order.
    #[must_use]
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    /// Frames left out at construction.
    #[must_use]
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The model.
    #[must_use]
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Forward kinematics of `q_rad` (rad or m, the model's coordinate order) into the link poses;
    /// allocates nothing. On an error the poses are those of the last successful update.
    pub fn update(&mut self, q_rad: &[f64]) -> Result<(), PoseError> {
        let nq = self.model.nq;
        if q_rad.len() != nq {
            return Err(PoseError::Length { got: q_rad.len(), nq });
        }
        if let Some(k) = q_rad.iter().position(|v| !v.is_finite()) {
            let joint = self.joint_names.get(k).cloned().unwrap_or_else(|| format!("#{k}"));
            return Err(PoseError::NotFinite { joint, value: q_rad[k] });
        }
        forward_kinematics(&self.model, &mut self.data, q_rad)
            .map_err(|_| PoseError::Length { got: q_rad.len(), nq })?;
        for (link, out) in self.links.iter().zip(self.parent_m_link.iter_mut()) {
            if let Placement::Joint { joint, parent_link_m_parent_joint, joint_m_link } = &link.placement {
                *out = parent_link_m_parent_joint.compose(&self.data.li_m_i[*joint]).compose(joint_m_link);
            }
        }
        Ok(())
    }

    /// The link poses of the last update as a `foxglove.FrameTransforms` message stamped `time_s`.
    #[must_use]
    pub fn transforms(&self, time_s: f64) -> FrameTransformsJson<'_> {
        FrameTransformsJson { stamp: Stamp::from_time_s(time_s), links: &self.links, poses: &self.parent_m_link }
    }

    /// The joint values of `e` as a `foxglove.JointStates` message (the model's joints; entries beyond
    /// `e`'s `n_joints` are left out).
    #[must_use]
    pub fn joint_states<'a>(&'a self, e: &'a StateEstimate) -> JointStatesJson<'a> {
        let n = self.joint_names.len().min(e.n_joints as usize).min(e.q_rad.len());
        JointStatesJson { stamp: Stamp::from_time_s(e.time_s), names: &self.joint_names[..n], e }
    }
}

/// Foxglove's `time`: seconds and nanoseconds since the estimates' time origin.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Stamp {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds, 0 … 999 999 999.
    pub nsec: u32,
}

impl Stamp {
    /// `time_s` rounded to the nanosecond (0 when negative or not finite, the last second of `u32` at most).
    #[must_use]
    pub fn from_time_s(time_s: f64) -> Self {
        let ns = crate::time_ns(time_s);
        let sec = ns / 1_000_000_000;
        match u32::try_from(sec) {
            Ok(sec) => Self { sec, nsec: (ns % 1_000_000_000) as u32 },
            Err(_) => Self { sec: u32::MAX, nsec: 999_999_999 },
        }
    }
}

#[derive(Serialize)]
struct Vector3Json {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize)]
struct QuaternionJson {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize)]
struct FrameTransformJson<'a> {
    timestamp: Stamp,
    parent_frame_id: &'a str,
    child_frame_id: &'a str,
    translation: Vector3Json,
    rotation: QuaternionJson,
}

/// The unit quaternion `[x, y, z, w]` (`w ≥ 0`) of a rotation matrix (Shepperd's method: the largest of
/// the four squared components is found first, so no division by a small number).
#[must_use]
pub fn quaternion_xyzw(r: &Mat3) -> [f64; 4] {
    let (m00, m11, m22) = (r[(0, 0)], r[(1, 1)], r[(2, 2)]);
    let trace = m00 + m11 + m22;
    let q = if trace > 0.0 {
        let s = 2.0 * (1.0 + trace).sqrt(); // 4w
        [(r[(2, 1)] - r[(1, 2)]) / s, (r[(0, 2)] - r[(2, 0)]) / s, (r[(1, 0)] - r[(0, 1)]) / s, 0.25 * s]
    } else if m00 > m11 && m00 > m22 {
        let s = 2.0 * (1.0 + m00 - m11 - m22).sqrt(); // 4x
        [0.25 * s, (r[(0, 1)] + r[(1, 0)]) / s, (r[(0, 2)] + r[(2, 0)]) / s, (r[(2, 1)] - r[(1, 2)]) / s]
    } else if m11 > m22 {
        let s = 2.0 * (1.0 + m11 - m00 - m22).sqrt(); // 4y
        [(r[(0, 1)] + r[(1, 0)]) / s, 0.25 * s, (r[(1, 2)] + r[(2, 1)]) / s, (r[(0, 2)] - r[(2, 0)]) / s]
    } else {
        let s = 2.0 * (1.0 + m22 - m00 - m11).sqrt(); // 4z
        [(r[(0, 2)] + r[(2, 0)]) / s, (r[(1, 2)] + r[(2, 1)]) / s, 0.25 * s, (r[(1, 0)] - r[(0, 1)]) / s]
    };
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
    q.map(|v| sign * v / norm)
}

/// A `foxglove.FrameTransforms` message borrowing the link poses ([`LinkPoses::transforms`]).
#[derive(Debug)]
pub struct FrameTransformsJson<'a> {
    stamp: Stamp,
    links: &'a [Link],
    poses: &'a [Se3],
}

struct TransformList<'a>(&'a FrameTransformsJson<'a>);

impl Serialize for TransformList<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let stamp = self.0.stamp;
        s.collect_seq(self.0.links.iter().zip(self.0.poses).map(|(link, m)| {
            let [x, y, z, w] = quaternion_xyzw(&m.rotation);
            let t = &m.translation;
            FrameTransformJson {
                timestamp: stamp,
                parent_frame_id: &link.parent,
                child_frame_id: &link.name,
                translation: Vector3Json { x: t.x, y: t.y, z: t.z },
                rotation: QuaternionJson { x, y, z, w },
            }
        }))
    }
}

impl Serialize for FrameTransformsJson<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut st = s.serialize_struct("FrameTransforms", 1)?;
        st.serialize_field("transforms", &TransformList(self))?;
        st.end()
    }
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

#[derive(Serialize)]
struct JointStateJson<'a> {
    name: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    position: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    velocity: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    effort: Option<f64>,
}

/// A `foxglove.JointStates` message borrowing an estimate ([`LinkPoses::joint_states`]).
#[derive(Debug)]
pub struct JointStatesJson<'a> {
    stamp: Stamp,
    names: &'a [String],
    e: &'a StateEstimate,
}

struct JointList<'a>(&'a JointStatesJson<'a>);

impl Serialize for JointList<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let e = self.0.e;
        s.collect_seq(self.0.names.iter().enumerate().map(|(j, name)| JointStateJson {
            name,
            position: finite(e.q_rad[j]),
            velocity: finite(e.qd_radps[j]),
            effort: finite(e.tau_nm[j]),
        }))
    }
}

impl Serialize for JointStatesJson<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut st = s.serialize_struct("JointStates", 2)?;
        st.serialize_field("timestamp", &self.stamp)?;
        st.serialize_field("joints", &JointList(self))?;
        st.end()
    }
}

/// JSON Schemas of the two messages, following Foxglove's documented field lists.
pub mod schema {
    use super::{Value, json};

    fn number(d: &str) -> Value {
        json!({"type": "number", "description": d})
    }

    fn time() -> Value {
        json!({
            "title": "time",
            "type": "object",
            "description": "seconds and nanoseconds since the estimates' time origin (their time_s)",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
            },
        })
    }

    fn object(title: &str, description: &str, properties: Value) -> Value {
        json!({"title": title, "type": "object", "description": description, "properties": properties})
    }

    /// `foxglove.FrameTransforms` (with `foxglove.FrameTransform`, `foxglove.Vector3`,
    /// `foxglove.Quaternion` and `time` inline).
    #[must_use]
    pub fn frame_transforms() -> Value {
        let vector3 = object(
            "foxglove.Vector3",
            "translation of the child frame's origin in the parent frame, m",
            json!({"x": number("x, m"), "y": number("y, m"), "z": number("z, m")}),
        );
        let quaternion = object(
            "foxglove.Quaternion",
            "rotation of the child frame in the parent frame, unit quaternion",
            json!({"x": number("x"), "y": number("y"), "z": number("z"), "w": number("w")}),
        );
        let transform = object(
            "foxglove.FrameTransform",
            "pose of a child frame in its parent frame (parent_M_child)",
            json!({
                "timestamp": time(),
                "parent_frame_id": {"type": "string", "description": "parent frame (link name, or world)"},
                "child_frame_id": {"type": "string", "description": "child frame (link name)"},
                "translation": vector3,
                "rotation": quaternion,
            }),
        );
        let mut s = object(
            super::FRAME_TRANSFORMS_SCHEMA,
            "the model's link poses at one estimate",
            json!({"transforms": {"type": "array", "items": transform}}),
        );
        s["$schema"] = json!("https://json-schema.org/draft/2020-12/schema");
        s
    }

    /// `foxglove.JointStates` (with `foxglove.JointState` and `time` inline).
    #[must_use]
    pub fn joint_states() -> Value {
        let joint = json!({
            "title": "foxglove.JointState",
            "type": "object",
            "description": "one joint (revolute or prismatic); values that are not finite are left out",
            "properties": {
                "name": {"type": "string", "description": "joint name"},
                "position": number("rad (revolute) or m (prismatic)"),
                "velocity": number("rad/s or m/s"),
                "acceleration": number("rad/s^2 or m/s^2 (not written by kinefuse)"),
                "effort": number("N m or N"),
            },
            "required": ["name"],
        });
        let mut s = object(
            super::JOINT_STATES_SCHEMA,
            "the joints of one estimate (estimator state order)",
            json!({"timestamp": time(), "joints": {"type": "array", "items": joint}}),
        );
        s["$schema"] = json!("https://json-schema.org/draft/2020-12/schema");
        s
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use kinefuse_model::{frame_placement, parse_urdf};

    const URDF: &str = r#"<robot name="t"><link name="base"/>
      <link name="a"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
      <link name="b"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
      <link name="tool"/>
      <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><origin xyz="0 0 0.3" rpy="0.1 0 0"/>
        <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="s" type="prismatic"><parent link="a"/><child link="b"/><origin xyz="0.2 0 0" rpy="0 0.4 0.2"/>
        <axis xyz="0 1 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="fix" type="fixed"><parent link="b"/><child link="tool"/><origin xyz="0 0 0.1" rpy="0 0 1.5"/></joint>
    </robot>"#;

    /// `world_M_link` of every link by chaining the emitted transforms (parents first or not).
    fn chained(p: &LinkPoses) -> Vec<Se3> {
        let by_name = |n: &str| p.links().iter().position(|l| l.name == n);
        (0..p.links().len())
            .map(|mut k| {
                let mut m = p.parent_m_link()[k];
                while let Some(parent) = by_name(&p.links()[k].parent) {
                    m = p.parent_m_link()[parent].compose(&m);
                    k = parent;
                }
                assert_eq!(p.links()[k].parent, WORLD_FRAME);
                m
            })
            .collect()
    }

    fn assert_close(a: &Se3, b: &Se3, what: &str) {
        let d = (a.rotation - b.rotation).amax().max((a.translation - b.translation).amax());
        assert!(d < 1e-12, "{what}: {d:e}");
    }

    /// After `p.update(q)`, every link's chained transform is the model's placement of its frame.
    fn assert_chained_are_placements(p: &mut LinkPoses, model: &Model, q: &[f64]) {
        p.update(q).unwrap();
        let mut data = Data::new(model);
        forward_kinematics(model, &mut data, q).unwrap();
        for (link, m) in p.links().iter().zip(chained(p)) {
            let want = frame_placement(model, &data, model.frame_id(&link.name).unwrap()).unwrap();
            assert_close(&m, &want, &link.name);
        }
    }

    #[test]
    fn chained_transforms_are_the_frame_placements() {
        let model = parse_urdf(URDF).unwrap();
        let mut p = LinkPoses::new(model.clone()).unwrap();
        let names: Vec<(&str, &str)> = p.links().iter().map(|l| (l.name.as_str(), l.parent.as_str())).collect();
        assert_eq!(names, [("base", "world"), ("a", "base"), ("b", "a"), ("tool", "b")]);
        let q = [0.7, -0.3];
        assert_chained_are_placements(&mut p, &model, &q);
        assert!(matches!(p.update(&[0.1]), Err(PoseError::Length { got: 1, nq: 2 })));
        let e = p.update(&[0.1, f64::NAN]).unwrap_err().to_string();
        assert!(e.contains("joint 's'"), "{e}");
    }

    #[test]
    fn quaternions_round_trip_every_branch() {
        let rot = |axis: [f64; 3], angle: f64| {
            let a = kinefuse_model::Vec3::new(axis[0], axis[1], axis[2]).normalize();
            let r = rodrigues(&a, angle);
            (r, a, angle)
        };
        for (axis, angle) in [
            ([1.0, 0.0, 0.0], 3.1),
            ([0.0, 1.0, 0.0], 3.0),
            ([0.0, 0.0, 1.0], 2.9),
            ([1.0, 2.0, 3.0], 0.4),
            ([0.0, 0.0, 1.0], 0.0),
        ] {
            let (r, a, angle) = rot(axis, angle);
            let [x, y, z, w] = quaternion_xyzw(&r);
            let (s, c) = (angle / 2.0).sin_cos();
            let want = [a.x * s, a.y * s, a.z * s, c];
            for (g, wv) in [x, y, z, w].iter().zip(want) {
                assert!((g - wv).abs() < 1e-14, "{axis:?} {angle}: {:?} vs {want:?}", [x, y, z, w]);
            }
        }
    }

    /// Rodrigues' formula (independent of the code under test).
    fn rodrigues(a: &kinefuse_model::Vec3, angle: f64) -> Mat3 {
        let k = Mat3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0);
        Mat3::identity() + k * angle.sin() + k * k * (1.0 - angle.cos())
    }

    #[test]
    fn messages_are_foxglove_json() {
        let mut p = LinkPoses::new(parse_urdf(URDF).unwrap()).unwrap();
        p.update(&[0.0, 0.0]).unwrap();
        let v = serde_json::to_value(p.transforms(12.000_000_001_4)).unwrap();
        let t = &v["transforms"][3];
        assert_eq!(t["timestamp"], json!({"sec": 12, "nsec": 1}));
        assert_eq!((t["parent_frame_id"].as_str(), t["child_frame_id"].as_str()), (Some("b"), Some("tool")));
        assert_eq!(t["translation"], json!({"x": 0.0, "y": 0.0, "z": 0.1}));
        let keys = |v: &Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
        let sch = schema::frame_transforms();
        let item = &sch["properties"]["transforms"]["items"];
        assert_eq!(keys(t), keys(&item["properties"]));
        assert_eq!(keys(&t["rotation"]), keys(&item["properties"]["rotation"]["properties"]));
        let mut e = StateEstimate::empty(2);
        e.time_s = -1.0;
        e.q_rad[..2].copy_from_slice(&[0.5, f64::NAN]);
        e.qd_radps[..2].copy_from_slice(&[1.0, 2.0]);
        e.tau_nm[..2].copy_from_slice(&[3.0, f64::INFINITY]);
        let j = serde_json::to_value(p.joint_states(&e)).unwrap();
        assert_eq!(
            j,
            json!({"timestamp": {"sec": 0, "nsec": 0}, "joints": [
                {"name": "j1", "position": 0.5, "velocity": 1.0, "effort": 3.0},
                {"name": "s", "velocity": 2.0},
            ]})
        );
        assert_eq!(Stamp::from_time_s(1e12), Stamp { sec: u32::MAX, nsec: 999_999_999 });
    }

    #[test]
    fn a_root_called_world_is_the_world_frame() {
        let urdf = URDF.replace("\"base\"", "\"world\"");
        let p = LinkPoses::new(parse_urdf(&urdf).unwrap()).unwrap();
        let names: Vec<(&str, &str)> = p.links().iter().map(|l| (l.name.as_str(), l.parent.as_str())).collect();
        assert_eq!(names, [("a", "world"), ("b", "a"), ("tool", "b")]);
        assert!(p.warnings().is_empty());
    }

    /// The bundled 38-DoF OpenSim human read from its `.osim`: every body, offset, IMU and marker frame is
    /// a link, the tree reaches `world`, and the chained poses are the model's frame placements.
    #[test]
    fn the_osim_human_is_a_tree_of_its_frames() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/human_opensim/human38.osim");
        let model = kinefuse_model::load_osim(&path).unwrap();
        let mut p = LinkPoses::new(model.clone()).unwrap();
        assert!(p.warnings().is_empty(), "{:?}", p.warnings());
        assert_eq!(p.links().len(), model.frames.len());
        assert_eq!(p.joint_names().len(), 38);
        for name in ["pelvis", "femur_r", "tibia_l_imu", "hand_r", "ground_pelvis/pelvis_offset"] {
            assert!(p.links().iter().any(|l| l.name == name), "{name}");
        }
        let q: Vec<f64> = (0..model.nq).map(|k| 0.05 * (k as f64 + 1.0).sin()).collect();
        assert_chained_are_placements(&mut p, &model, &q);
        let text = serde_json::to_string(&p.transforms(0.5)).unwrap();
        assert!(!text.contains("null"), "non-finite pose in {}", &text[..200]);
    }
}
