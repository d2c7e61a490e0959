//! The stick figure: the model of the pipeline's `[estimator] config` and its forward kinematics.
//!
//! Points are the origins of the model's joint frames (body `i` at index `i − 1`, world coordinates, m),
//! followed by one "tip" per leaf body (its centre of mass, when it is away from the joint origin), so the
//! last segment of a chain has a length too. Segments join each body's origin to its parent body's; bodies
//! whose parent is the fixed world get none (a long line from the world origin to a model placed far from
//! it would dwarf the figure).

use std::path::Path;

use anyhow::Context as _;
use kinefuse_model::{Data, JointModel, Model, Vec3, forward_kinematics};
use serde::Serialize;

/// One joint (state variable) as the page labels it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct JointInfo {
    /// Joint name.
    pub name: String,
    /// `revolute` or `prismatic`.
    pub kind: &'static str,
    /// Unit of the position on the page: `deg` (revolute) or `m`.
    pub q_unit: &'static str,
    /// Unit of the effort: `N m` (revolute) or `N`.
    pub tau_unit: &'static str,
}

/// The model, its joints in state order and the figure's topology.
#[derive(Clone, Debug)]
pub struct Scene {
    model: Model,
    /// Joints in state order (`q_rad[k]` is `joints[k]`).
    pub joints: Vec<JointInfo>,
    /// Revolute flag per state index (angles shown in degrees).
    pub revolute: Vec<bool>,
    /// Point labels (joint names, then `<joint> (centre of mass)` for the tips).
    pub point_names: Vec<String>,
    /// Index pairs into the points.
    pub segments: Vec<[usize; 2]>,
    /// Leaf bodies and their centre of mass in body coordinates.
    tips: Vec<(usize, Vec3)>,
    /// Opposite of gravity, unit (the figure's "up"); +z when the model has no gravity.
    pub up: [f64; 3],
    /// The model's name.
    pub model_name: String,
}

impl Scene {
    /// The model an estimator config names (`[model]`, with its locked joints and gravity), as the
    /// estimator loads it.
    pub fn load(estimator_config: &Path) -> anyhow::Result<Self> {
        let cfg = kinefuse_config::load(estimator_config)
            .with_context(|| format!("[estimator] config = {}", estimator_config.display()))?;
        let model = kinefuse_config::load_model(&cfg)?;
        Self::from_model(model)
    }

    /// The scene of `model` (only 1-DoF revolute and prismatic joints exist in kinefuse models).
    pub fn from_model(model: Model) -> anyhow::Result<Self> {
        let nb = model.njoints().saturating_sub(1);
        anyhow::ensure!(model.nq == nb, "the model has {} coordinates for {nb} joints", model.nq);
        let mut joints = vec![None; model.nq];
        for i in 1..model.njoints() {
            let (kind, q_unit, tau_unit) = match model.joints[i] {
                JointModel::Prismatic { .. } => ("prismatic", "m", "N"),
                _ => ("revolute", "deg", "N m"),
            };
            let k = model.idx_q[i];
            anyhow::ensure!(k < model.nq, "joint {} has state index {k} of {}", model.joint_names[i], model.nq);
            joints[k] = Some(JointInfo { name: model.joint_names[i].clone(), kind, q_unit, tau_unit });
        }
        let joints: Vec<JointInfo> = joints.into_iter().collect::<Option<_>>().context("joint state indices")?;
        let revolute = joints.iter().map(|j| j.kind == "revolute").collect();
        let mut point_names: Vec<String> = model.joint_names.iter().skip(1).cloned().collect();
        let mut segments = Vec::new();
        for i in 1..model.njoints() {
            let p = model.parents[i];
            if p >= 1 {
                segments.push([p - 1, i - 1]);
            }
        }
        let mut tips = Vec::new();
        for i in 1..model.njoints() {
            let leaf = !model.parents.iter().skip(1).any(|&p| p == i);
            let y = &model.inertias[i];
            if !leaf || !(y.mass > 0.0) {
                continue;
            }
            let com = y.h / y.mass;
            if com.norm() > 1e-6 && com.iter().all(|c| c.is_finite()) {
                segments.push([i - 1, point_names.len()]);
                point_names.push(format!("{} (centre of mass)", model.joint_names[i]));
                tips.push((i, com));
            }
        }
        let g = model.gravity;
        let up = if g.norm() > 0.0 && g.iter().all(|c| c.is_finite()) { -g / g.norm() } else { Vec3::z() };
        Ok(Self {
            model_name: model.name.clone(),
            model,
            joints,
            revolute,
            point_names,
            segments,
            tips,
            up: [up.x, up.y, up.z],
        })
    }

    /// Number of joints (state size of q).
    #[must_use]
    pub fn n_joints(&self) -> usize {
        self.joints.len()
    }

    /// The points (see the module docs) for joint positions `q_rad`, world coordinates, m. `None` when `q_rad`
    /// has the wrong length or a non-finite value (the figure keeps its last pose).
    #[must_use]
    pub fn points_m(&self, q_rad: &[f64]) -> Option<Vec<[f64; 3]>> {
        if q_rad.len() != self.model.nq || q_rad.iter().any(|q| !q.is_finite()) {
            return None;
        }
        let mut data = Data::new(&self.model);
        forward_kinematics(&self.model, &mut data, q_rad).ok()?;
        let mut out: Vec<[f64; 3]> = Vec::with_capacity(self.point_names.len());
        for m in data.o_m_i.iter().skip(1) {
            out.push([m.translation.x, m.translation.y, m.translation.z]);
        }
        for (i, com) in &self.tips {
            let p = data.o_m_i[*i].act_point(com);
            out.push([p.x, p.y, p.z]);
        }
        out.iter().flatten().all(|c| c.is_finite()).then_some(out)
    }

    /// `q` in page units: degrees for revolute joints, m for prismatic ones.
    #[must_use]
    pub fn q_display(&self, k: usize, q: f64) -> f64 {
        if self.revolute.get(k).copied().unwrap_or(false) { q.to_degrees() } else { q }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const URDF: &str = r#"<robot name="two"><link name="base"/>
      <link name="a"><inertial><origin xyz="0 0 -0.5"/><mass value="1"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial></link>
      <link name="b"><inertial><origin xyz="0 0 -0.25"/><mass value="1"/>
        <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial></link>
      <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="1 0 0"/>
        <limit lower="-3" upper="3" effort="10" velocity="10"/></joint>
      <joint name="j2" type="prismatic"><parent link="a"/><child link="b"/><origin xyz="0 0 -1"/>
        <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="10"/></joint></robot>"#;

    #[test]
    fn points_segments_units() {
        let s = Scene::from_model(kinefuse_model::parse_urdf(URDF).unwrap()).unwrap();
        assert_eq!(s.joints.iter().map(|j| j.q_unit).collect::<Vec<_>>(), ["deg", "m"]);
        assert_eq!(s.point_names, ["j1", "j2", "j2 (centre of mass)"]);
        assert_eq!(s.segments, [[0, 1], [1, 2]]);
        assert_eq!(s.up, [0.0, 0.0, 1.0]);
        let p = s.points_m(&[std::f64::consts::FRAC_PI_2, 0.2]).unwrap();
        // j1 turns about x by 90°: the chain (0, 0, −1) points along +y; j2 slides 0.2 m along its z.
        let close = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
        assert!(close(p[0], [0.0, 0.0, 0.0]), "{p:?}");
        assert!(close(p[1], [0.0, 0.8, 0.0]), "{p:?}");
        assert!(close(p[2], [0.0, 1.05, 0.0]), "{p:?}");
        assert_eq!(s.q_display(0, std::f64::consts::PI), 180.0);
        assert_eq!(s.q_display(1, 0.5), 0.5);
        assert!(s.points_m(&[0.0]).is_none());
        assert!(s.points_m(&[f64::NAN, 0.0]).is_none());
    }
}
