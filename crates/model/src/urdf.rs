//! URDF → [`Model`] conversion (once; the hot path never sees XML).
//!
//! * Movable joints (`revolute`, `continuous`, `prismatic`) become model joints in depth-first order
//!   (children in the order their joints appear in the file), so `parents[i] < i`.
//! * `fixed` joints are merged: the child link's inertia is added to its parent body and the link stays
//!   addressable as a [`Frame`](crate::Frame) (IMUs and markers are fixed child links).
//! * `floating`, `planar`, `spherical` and `<mimic>` joints are rejected with the joint's name.
//! * Gravity is not part of URDF: the model starts with ROS's `(0, 0, −9.81)`; set yours with
//!   [`Model::with_gravity`].

use std::collections::HashMap;
use std::path::Path;

use nalgebra::SymmetricEigen;

use crate::error::ModelError;
use crate::model::{JointIndex, JointModel, JointParams, Model, ModelBuilder};
use crate::spatial::{Inertia, Mat3, Se3, Vec3};

/// Loads a URDF file.
pub fn load_urdf(path: impl AsRef<Path>) -> Result<Model, ModelError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path)
        .map_err(|e| ModelError::UrdfParse { path: path.to_path_buf(), message: e.to_string() })?;
    let robot = urdf_rs::read_from_string(&text)
        .map_err(|e| ModelError::UrdfParse { path: path.to_path_buf(), message: e.to_string() })?;
    Model::try_from(&robot)
}

/// Parses URDF text.
pub fn parse_urdf(text: &str) -> Result<Model, ModelError> {
    let robot = urdf_rs::read_from_string(text)
        .map_err(|e| ModelError::UrdfParse { path: "<string>".into(), message: e.to_string() })?;
    Model::try_from(&robot)
}

/// Loads a URDF file with some movable joints **locked**: each `(joint, q)` becomes a fixed joint at
/// position `q` (rad or m), its child merged into the parent body like any fixed link. The remaining
/// movable joints are the model's degrees of freedom (e.g. estimate 6 of a robot's 7 joints).
pub fn load_urdf_locked(path: impl AsRef<Path>, locked: &[(String, f64)]) -> Result<Model, ModelError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path)
        .map_err(|e| ModelError::UrdfParse { path: path.to_path_buf(), message: e.to_string() })?;
    let mut robot = urdf_rs::read_from_string(&text)
        .map_err(|e| ModelError::UrdfParse { path: path.to_path_buf(), message: e.to_string() })?;
    lock_joints(&mut robot, locked)?;
    Model::try_from(&robot)
}

/// Turns the named movable joints of a parsed URDF into fixed joints at the given positions.
pub fn lock_joints(robot: &mut urdf_rs::Robot, locked: &[(String, f64)]) -> Result<(), ModelError> {
    for (name, q) in locked {
        let movable: Vec<String> = robot
            .joints
            .iter()
            .filter(|j| !matches!(j.joint_type, urdf_rs::JointType::Fixed))
            .map(|j| j.name.clone())
            .collect();
        let Some(j) = robot.joints.iter_mut().find(|j| &j.name == name) else {
            return Err(ModelError::UnknownJoint {
                name: name.clone(),
                candidates: crate::error::close_names(name, movable.iter().map(String::as_str)),
            });
        };
        let axis = Vec3::new(j.axis.xyz.0[0], j.axis.xyz.0[1], j.axis.xyz.0[2]);
        let motion = match j.joint_type {
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous if axis.norm() > 1e-12 => {
                JointModel::revolute(axis).transform(*q)
            }
            urdf_rs::JointType::Prismatic if axis.norm() > 1e-12 => JointModel::prismatic(axis).transform(*q),
            urdf_rs::JointType::Fixed => continue,
            _ => {
                return Err(ModelError::UnsupportedJoint {
                    joint: j.name.clone(),
                    kind: format!("{:?} (cannot be locked)", j.joint_type).to_lowercase(),
                });
            }
        };
        let origin = pose_to_se3(&format!("joint '{}'", j.name), &j.origin)?.compose(&motion);
        let (r, p, y) = nalgebra::Rotation3::from_matrix_unchecked(origin.rotation).euler_angles();
        j.origin.xyz = urdf_rs::Vec3([origin.translation.x, origin.translation.y, origin.translation.z]);
        j.origin.rpy = urdf_rs::Vec3([r, p, y]);
        j.joint_type = urdf_rs::JointType::Fixed;
    }
    Ok(())
}

fn pose_to_se3(element: &str, pose: &urdf_rs::Pose) -> Result<Se3, ModelError> {
    let (xyz, rpy) = (pose.xyz.0, pose.rpy.0);
    if xyz.iter().chain(rpy.iter()).any(|v| !v.is_finite()) {
        return Err(ModelError::NonFinite { element: element.to_string(), field: "origin" });
    }
    Ok(Se3::from_xyz_rpy(xyz, rpy))
}

fn link_inertia(link: &urdf_rs::Link, warnings: &mut Vec<String>) -> Result<Inertia, ModelError> {
    let inertial = &link.inertial;
    let origin = pose_to_se3(&format!("link '{}' <inertial>", link.name), &inertial.origin)?;
    let m = inertial.mass.value;
    let i = &inertial.inertia;
    let vals = [m, i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz];
    if vals.iter().any(|v| !v.is_finite()) {
        return Err(ModelError::NonFinite { element: format!("link '{}'", link.name), field: "inertial" });
    }
    if m < 0.0 {
        return Err(ModelError::NonPhysicalInertia { link: link.name.clone(), reason: format!("negative mass {m}") });
    }
    let ic = Mat3::new(i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz);
    let eig = SymmetricEigen::new(ic).eigenvalues;
    let scale = eig.iter().fold(0.0_f64, |a, b| a.max(b.abs())).max(1e-300);
    let tol = 1e-9 * scale;
    if eig.iter().any(|&l| l < -tol) {
        return Err(ModelError::NonPhysicalInertia {
            link: link.name.clone(),
            reason: format!("inertia tensor not positive semi-definite (principal moments {:?})", eig.as_slice()),
        });
    }
    let (a, b, c) = (eig[0], eig[1], eig[2]);
    if a + b < c - tol || a + c < b - tol || b + c < a - tol {
        // Physically impossible for a real body, but common in hand-made models (e.g. the TCMA pendulum's
        // fixed `static` body); it cannot make M indefinite, so it is reported, not rejected.
        warnings.push(format!(
            "link '{}': principal moments of inertia {:?} violate the triangle inequality",
            link.name,
            eig.as_slice()
        ));
    }
    // Inertia about the COM, expressed in the inertial frame (COM at its origin) → link frame.
    let local = Inertia::from_com(m, Vec3::zeros(), ic);
    Ok(origin.act_inertia(&local))
}

impl TryFrom<&urdf_rs::Robot> for Model {
    type Error = ModelError;

    fn try_from(robot: &urdf_rs::Robot) -> Result<Model, ModelError> {
        let tree = LinkTree::of(robot)?;
        let root = tree.root;
        let mut builder = ModelBuilder::new(&robot.name, &robot.links[root].name);
        // (body joint index, link placement in that body) per link.
        let mut link_body: Vec<Option<(JointIndex, Se3)>> = vec![None; robot.links.len()];
        link_body[root] = Some((0, Se3::IDENTITY));
        // Depth-first traversal; a stack of joints to process, in file order.
        let mut stack: Vec<usize> = tree.children[root].iter().rev().copied().collect();
        let mut visited = 1usize;
        while let Some(ji) = stack.pop() {
            let j = &robot.joints[ji];
            let parent_link = tree.link_index[j.parent.link.as_str()];
            let child_link = tree.link_index[j.child.link.as_str()];
            let Some((body, parent_in_body)) = link_body[parent_link] else {
                return Err(ModelError::Cycle { link: j.parent.link.clone() });
            };
            if j.mimic.is_some() {
                return Err(ModelError::Mimic { joint: j.name.clone() });
            }
            let origin = pose_to_se3(&format!("joint '{}'", j.name), &j.origin)?;
            let placement = parent_in_body.compose(&origin);
            let (model_joint, params) = joint_model(j)?;
            let child_name = &robot.links[child_link].name;
            link_body[child_link] = Some(match model_joint {
                Some(mj) => {
                    let id = builder.add_joint(body, &j.name, mj, placement, params, child_name);
                    (id, Se3::IDENTITY)
                }
                None => {
                    builder.add_frame(child_name, body, placement);
                    (body, placement)
                }
            });
            visited += 1;
            stack.extend(tree.children[child_link].iter().rev().copied());
        }
        if visited != robot.links.len() {
            let l = (0..robot.links.len()).find(|&l| link_body[l].is_none()).unwrap_or(0);
            return Err(ModelError::Cycle { link: robot.links[l].name.clone() });
        }
        // Inertias.
        let mut warnings = Vec::new();
        for (li, link) in robot.links.iter().enumerate() {
            let y = link_inertia(link, &mut warnings)?;
            if let Some((body, placement)) = link_body[li] {
                builder.add_inertia(body, &placement, &y);
            }
        }
        let mut model = builder.build();
        model.warnings = warnings;
        check_no_massless_subtree(&model)?;
        Ok(model)
    }
}

/// The links of a robot as a tree.
struct LinkTree<'r> {
    /// Link name → index.
    link_index: HashMap<&'r str, usize>,
    /// The joints whose parent is each link, in file order.
    children: Vec<Vec<usize>>,
    /// The one link without a parent joint.
    root: usize,
}

impl<'r> LinkTree<'r> {
    /// Names → indices, uniqueness; the parent joint of each link and the children of each link; an error
    /// for a duplicate name, a joint naming a missing link, a link with two parents, or not one root.
    fn of(robot: &'r urdf_rs::Robot) -> Result<Self, ModelError> {
        let mut link_index: HashMap<&str, usize> = HashMap::new();
        for (i, l) in robot.links.iter().enumerate() {
            if link_index.insert(l.name.as_str(), i).is_some() {
                return Err(ModelError::DuplicateName { kind: "link", name: l.name.clone() });
            }
        }
        let mut joint_names = HashMap::new();
        for j in &robot.joints {
            if joint_names.insert(j.name.as_str(), ()).is_some() {
                return Err(ModelError::DuplicateName { kind: "joint", name: j.name.clone() });
            }
        }
        // Parent joint of each link; children of each link.
        let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
        for (ji, j) in robot.joints.iter().enumerate() {
            let p = *link_index.get(j.parent.link.as_str()).ok_or_else(|| ModelError::DanglingLink {
                joint: j.name.clone(),
                role: "parent",
                link: j.parent.link.clone(),
            })?;
            let c = *link_index.get(j.child.link.as_str()).ok_or_else(|| ModelError::DanglingLink {
                joint: j.name.clone(),
                role: "child",
                link: j.child.link.clone(),
            })?;
            if let Some(prev) = parent_joint[c] {
                return Err(ModelError::MultipleParents {
                    link: j.child.link.clone(),
                    first: robot.joints[prev].name.clone(),
                    second: j.name.clone(),
                });
            }
            parent_joint[c] = Some(ji);
            children[p].push(ji);
        }
        let roots: Vec<usize> = (0..robot.links.len()).filter(|&l| parent_joint[l].is_none()).collect();
        if roots.len() != 1 {
            if let (true, Some(l)) = (roots.is_empty(), robot.links.first()) {
                return Err(ModelError::Cycle { link: l.name.clone() });
            }
            return Err(ModelError::Roots { found: roots.iter().map(|&l| robot.links[l].name.clone()).collect() });
        }
        Ok(LinkTree { link_index, children, root: roots[0] })
    }
}

/// A URDF joint's model (`None` for a fixed joint) and parameters (limits, damping, friction); an error for
/// a movable joint without a usable axis or a joint type the model does not support.
fn joint_model(j: &urdf_rs::Joint) -> Result<(Option<JointModel>, JointParams), ModelError> {
    let axis = Vec3::new(j.axis.xyz.0[0], j.axis.xyz.0[1], j.axis.xyz.0[2]);
    let axis_ok = axis.iter().all(|v| v.is_finite()) && axis.norm() > 1e-12;
    let (damping, friction) = j.dynamics.as_ref().map_or((0.0, 0.0), |d| (d.damping, d.friction));
    let mut params = JointParams { damping, friction, ..JointParams::default() };
    let lim = &j.limit;
    if lim.lower < lim.upper {
        params.lower = lim.lower;
        params.upper = lim.upper;
    }
    if lim.velocity > 0.0 {
        params.velocity = lim.velocity;
    }
    if lim.effort > 0.0 {
        params.effort = lim.effort;
    }
    let model_joint = match j.joint_type {
        urdf_rs::JointType::Fixed => None,
        urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous | urdf_rs::JointType::Prismatic if !axis_ok => {
            return Err(ModelError::InvalidAxis { joint: j.name.clone(), axis: j.axis.xyz.0 });
        }
        urdf_rs::JointType::Revolute => Some(JointModel::revolute(axis)),
        urdf_rs::JointType::Continuous => {
            params.lower = f64::NEG_INFINITY;
            params.upper = f64::INFINITY;
            Some(JointModel::revolute(axis))
        }
        urdf_rs::JointType::Prismatic => Some(JointModel::prismatic(axis)),
        urdf_rs::JointType::Floating => {
            return Err(ModelError::UnsupportedJoint { joint: j.name.clone(), kind: "floating".into() });
        }
        urdf_rs::JointType::Planar => {
            return Err(ModelError::UnsupportedJoint { joint: j.name.clone(), kind: "planar".into() });
        }
        urdf_rs::JointType::Spherical => {
            return Err(ModelError::UnsupportedJoint { joint: j.name.clone(), kind: "spherical".into() });
        }
    };
    Ok((model_joint, params))
}

/// A movable joint whose whole subtree is massless makes M singular: an error naming the first one.
pub(crate) fn check_no_massless_subtree(model: &Model) -> Result<(), ModelError> {
    let mut subtree_empty: Vec<bool> = model.inertias.iter().map(Inertia::is_zero).collect();
    for i in (1..model.njoints()).rev() {
        if !subtree_empty[i] {
            subtree_empty[model.parents[i]] = false;
        }
    }
    for i in 1..model.njoints() {
        if subtree_empty[i] {
            let link = model.frames.iter().find(|f| f.parent_joint == i).map_or(String::new(), |f| f.name.clone());
            return Err(ModelError::MissingInertial { joint: model.joint_names[i].clone(), link });
        }
    }
    Ok(())
}
