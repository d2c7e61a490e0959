//! `.osim` import: the OpenSim models against their URDF equivalents, and bad inputs.
//!
//! Equivalence (5+ random states each, 1e-12): the same movable joints in the same order, the same world
//! placement of every comparable frame, the same ideal IMU reading at every such frame (after
//! `forward_kinematics_acc` with a random q̈, and after `aba` with a random τ), the same RNEA torques and
//! the same ABA accelerations.
//!
//! * `human38.osim` ≡ `human38.urdf`: the URDF was written as the .osim's equivalent with the same names
//!   (bodies, `<joint>_dummy<k>` intermediate links, `<segment>_imu` IMU frames, markers), so every URDF
//!   frame is compared with the osim frame of the same name.
//! * TCMA: the URDFs are the `.osim` models converted (data/tcma/README.md), with other frame names, so
//!   the pairs are: URDF link `<body>` = OpenSim body `<body>` for the KUKA; for the pendulum the URDF link
//!   frames are the PinJoint child offset frames (`upper` = `j1/upper_offset`, …) and `<body>_osim_body` are
//!   the OpenSim bodies; `imu_<body>` = `<body>_imu` (pendulum), `imu_link_k` = the script's IMU frames
//!   `FirstIMU` … `SixthIMU` (the registered .osim also has the `IMU1..6` frames of the original model,
//!   which differ by < 1e-6 and are not used); `marker_<name>` = marker `<name>`. The KUKA's joint 7
//!   (`Rotation6_7`) is a fixed joint in the URDF and a prescribed constant 0 in the .osim, so both have 6
//!   DoF. URDF has no gravity: (0, −9.81, 0) is set on the URDF side, the .osim carries it.
#![allow(clippy::unwrap_used)]

mod common;

use common::Rng;
use kinefuse_model::*;

struct Diff {
    pose: f64,
    imu: f64,
    rnea: f64,
    aba: f64,
}

/// Largest |a − b| / max(1, |b|).
fn max_rel(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs() / y.abs().max(1.0)).fold(0.0, f64::max)
}

fn se3_diff(a: &Se3, b: &Se3) -> f64 {
    (a.rotation - b.rotation).amax().max((a.translation - b.translation).amax())
}

fn imu_vec(r: &ImuReading) -> [f64; 9] {
    let (g, f, w) = (r.gyro_radps, r.specific_force_mps2, r.angular_acceleration_radps2);
    [g.x, g.y, g.z, f.x, f.y, f.z, w.x, w.y, w.z]
}

/// Compares the models on `n` random states (the first at q = 0); `pairs` = (URDF frame, osim frame).
fn compare(urdf: &Model, osim: &Model, pairs: &[(String, String)], seed: u64, n: usize) -> Diff {
    assert_eq!(urdf.joint_names, osim.joint_names, "joint names and order");
    assert_eq!(urdf.nv, osim.nv);
    for (i, (a, b)) in urdf.joints.iter().zip(&osim.joints).enumerate() {
        assert_eq!(a.kind(), b.kind(), "joint {} kind", urdf.joint_names[i]);
    }
    assert!((urdf.gravity - osim.gravity).amax() == 0.0, "gravity {:?} vs {:?}", urdf.gravity, osim.gravity);
    assert!((urdf.total_mass() - osim.total_mass()).abs() < 1e-12);
    let ids: Vec<(usize, usize)> =
        pairs.iter().map(|(u, o)| (urdf.frame_id(u).unwrap(), osim.frame_id(o).unwrap())).collect();
    let (mut du, mut dos) = (Data::new(urdf), Data::new(osim));
    let mut rng = Rng(seed);
    let mut d = Diff { pose: 0.0, imu: 0.0, rnea: 0.0, aba: 0.0 };
    for trial in 0..n {
        let q: Vec<f64> = (0..urdf.nv)
            .map(|i| match urdf.joints[i + 1] {
                JointModel::Prismatic { .. } => rng.uniform(-1.0, 1.0),
                _ => rng.uniform(-1.2, 1.2),
            })
            .collect();
        let q = if trial == 0 { vec![0.0; urdf.nq] } else { q };
        let qd = rng.vec(urdf.nv, -2.0, 2.0);
        let qdd = rng.vec(urdf.nv, -10.0, 10.0);
        let tau = rng.vec(urdf.nv, -20.0, 20.0);
        // Kinematics and IMU readings with a given q̈.
        forward_kinematics_acc(urdf, &mut du, &q, &qd, &qdd).unwrap();
        forward_kinematics_acc(osim, &mut dos, &q, &qd, &qdd).unwrap();
        for (&(iu, io), (nu, no)) in ids.iter().zip(pairs) {
            let pu = frame_placement(urdf, &du, iu).unwrap();
            let po = frame_placement(osim, &dos, io).unwrap();
            let e = se3_diff(&pu, &po);
            assert!(e < 1e-12, "trial {trial}: frame {nu} / {no}: placement differs by {e:e}");
            d.pose = d.pose.max(e);
            let e = max_rel(
                &imu_vec(&imu_reading(osim, &dos, io).unwrap()),
                &imu_vec(&imu_reading(urdf, &du, iu).unwrap()),
            );
            assert!(e < 1e-12, "trial {trial}: frame {nu} / {no}: IMU reading differs by {e:e}");
            d.imu = d.imu.max(e);
        }
        // Inverse dynamics.
        let tu = rnea(urdf, &mut du, &q, &qd, &qdd).unwrap().clone();
        let to = rnea(osim, &mut dos, &q, &qd, &qdd).unwrap().clone();
        let e = max_rel(to.as_slice(), tu.as_slice());
        assert!(e < 1e-12, "trial {trial}: RNEA differs by {e:e} (relative; |tau| up to {:.1})", tu.amax());
        d.rnea = d.rnea.max(e);
        // Forward dynamics, and the IMU readings it leaves.
        let au = aba(urdf, &mut du, &q, &qd, &tau).unwrap().clone();
        let ao = aba(osim, &mut dos, &q, &qd, &tau).unwrap().clone();
        let e = max_rel(ao.as_slice(), au.as_slice());
        assert!(e < 1e-12, "trial {trial}: ABA differs by {e:e}");
        d.aba = d.aba.max(e);
        for (&(iu, io), (nu, no)) in ids.iter().zip(pairs) {
            let e = max_rel(
                &imu_vec(&imu_reading(osim, &dos, io).unwrap()),
                &imu_vec(&imu_reading(urdf, &du, iu).unwrap()),
            );
            assert!(e < 1e-12, "trial {trial}: frame {nu} / {no}: IMU reading after ABA differs by {e:e}");
            d.imu = d.imu.max(e);
        }
    }
    d
}

fn report(name: &str, pairs: usize, d: &Diff) {
    eprintln!(
        "{name}: {pairs} frames; max |Δ placement| {:.1e}, max rel Δ IMU {:.1e}, max rel Δ RNEA {:.1e}, max rel Δ ABA {:.1e}",
        d.pose, d.imu, d.rnea, d.aba
    );
}

#[test]
fn human38_osim_matches_its_urdf() {
    let urdf = load_urdf(common::data("human_opensim/human38.urdf")).unwrap();
    let imported = load_osim_detailed(common::data("human_opensim/human38.osim"), &[]).unwrap();
    let osim = &imported.model;
    assert_eq!(osim.nv, 38);
    assert!(osim.warnings.is_empty(), "{:?}", osim.warnings);
    // Every URDF frame (bodies, dummies, IMUs, markers) exists in the osim model under the same name.
    let pairs: Vec<(String, String)> = urdf.frames.iter().map(|f| (f.name.clone(), f.name.clone())).collect();
    assert_eq!(pairs.len(), 107);
    let d = compare(&urdf, osim, &pairs, 38, 8);
    report("human38", pairs.len(), &d);
    // The 17 IMU components name their offset frames; 51 markers.
    assert_eq!(imported.imus.len(), 17);
    assert!(imported.imus.iter().all(|i| i.name == format!("{}_sensor", i.frame) && i.frame.ends_with("_imu")));
    assert_eq!(imported.markers.len(), 51);
    // Coordinates in CoordinateSet order, with their defaults.
    assert_eq!(imported.coordinates.len(), 38);
    assert_eq!(imported.coordinates[0].name, "pelvis_tilt");
    let tz = imported.coordinates.iter().find(|c| c.name == "pelvis_tz").unwrap();
    assert_eq!((tz.joint.as_str(), tz.default_value, tz.fixed), ("ground_pelvis", 0.98, None));
    // Joint frames of the .osim are named frames too.
    osim.frame_id("hip_r/pelvis_offset").unwrap();
    osim.frame_id("knee_r/femur_r_offset").unwrap();
    // The body frame is the joint frame where the child offset has the body's origin (URDF-like axes).
    let knee = osim.joint_id("knee_flexion_r").unwrap();
    assert_eq!(osim.joints[knee], urdf.joints[knee]);
    assert_eq!(osim.frames[osim.frame_id("tibia_r").unwrap()].kind, FrameKind::Body);
}

fn tcma_pairs(name: &str, urdf: &Model) -> Vec<(String, String)> {
    let ordinal = ["FirstIMU", "SecondIMU", "ThirdIMU", "FourthIMU", "FifthIMU", "SixthIMU"];
    urdf.frames
        .iter()
        .map(|f| {
            let u = f.name.as_str();
            let o = if let Some(m) = u.strip_prefix("marker_") {
                m.to_string()
            } else if let Some(k) = u.strip_prefix("imu_link_") {
                ordinal[k.parse::<usize>().unwrap() - 1].to_string()
            } else if let Some(b) = u.strip_prefix("imu_") {
                format!("{b}_imu")
            } else if let Some(b) = u.strip_suffix("_osim_body") {
                b.to_string()
            } else if name == "pendulum" && ["upper", "middle", "lower"].contains(&u) {
                let j = ["j1", "j2", "j3"][["upper", "middle", "lower"].iter().position(|x| *x == u).unwrap()];
                format!("{j}/{u}_offset")
            } else {
                u.to_string()
            };
            (u.to_string(), o)
        })
        .collect()
}

#[test]
fn tcma_osim_models_match_their_urdfs() {
    for (name, osim_file, frames) in [
        ("pendulum", "pendulum_registered.osim", 31),
        ("iiwa7", "iiwa7_registered.osim", 39),
        ("iiwa7_markers", "iiwa7_markers_registered.osim", 39),
    ] {
        let urdf =
            load_urdf(common::tcma_model(&format!("{name}.urdf"))).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0));
        let osim = load_osim(common::tcma_model(&format!("osim/{osim_file}"))).unwrap();
        let pairs = tcma_pairs(name, &urdf);
        assert_eq!(pairs.len(), frames, "{name}: URDF frames");
        let d = compare(&urdf, &osim, &pairs, 7, 8);
        report(name, pairs.len(), &d);
        // Geometry etc. is ignored with one warning.
        let ignored: Vec<&String> = osim.warnings.iter().filter(|w| w.contains("ignored")).collect();
        assert_eq!(ignored.len(), 1, "{name}: {:?}", osim.warnings);
        assert!(ignored[0].contains("geometry"), "{}", ignored[0]);
    }
}

#[test]
fn locking_a_coordinate_matches_urdf_locking() {
    let locked = vec![("knee_flexion_r".to_string(), 0.4), ("pelvis_tx".to_string(), 0.2)];
    let urdf = load_urdf_locked(common::data("human_opensim/human38.urdf"), &locked).unwrap();
    let osim = load_osim_locked(common::data("human_opensim/human38.osim"), &locked).unwrap();
    assert_eq!(osim.nv, 36);
    let pairs: Vec<(String, String)> = ["tibia_r", "foot_r_imu", "RANK", "pelvis", "hand_l_imu"]
        .iter()
        .map(|n| (n.to_string(), n.to_string()))
        .collect();
    let d = compare(&urdf, &osim, &pairs, 3, 5);
    report("human38, 2 locked", pairs.len(), &d);
    let e = load_osim_locked(common::data("human_opensim/human38.osim"), &[("knee_flexon_r".into(), 0.0)]).unwrap_err();
    assert!(e.to_string().contains("knee_flexion_r"), "{e}");
}

// ------------------------------------------------------------------------------------------------------
// Bad inputs
// ------------------------------------------------------------------------------------------------------

/// A small valid model: ground → (PinJoint) → arm, a CustomJoint `wrist` to `hand`, an IMU frame, a marker.
fn small(joint: &str, wrist_axis: &str, hand_parent: &str, imu_frame: &str) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40600">
  <Model name="small">
    <components>
      <IMU name="arm_imu_sensor"><socket_frame>{imu_frame}</socket_frame></IMU>
    </components>
    <Ground name="ground" />
    <gravity>0 -9.81 0</gravity>
    <BodySet name="bodyset">
      <objects>
        <Body name="arm">
          <components>
            <PhysicalOffsetFrame name="arm_imu">
              <socket_parent>..</socket_parent>
              <translation>0.1 0 0</translation>
              <orientation>0.1 0.2 0.3</orientation>
            </PhysicalOffsetFrame>
          </components>
          <mass>1</mass>
          <mass_center>0 -0.2 0</mass_center>
          <inertia>0.01 0.002 0.01 0 0 0</inertia>
        </Body>
        <Body name="hand">
          <mass>0.5</mass>
          <mass_center>0 -0.05 0</mass_center>
          <inertia>0.001 0.001 0.001 0 0 0</inertia>
        </Body>
      </objects>
    </BodySet>
    <JointSet name="jointset">
      <objects>
        {joint}
        <CustomJoint name="wrist">
          <socket_parent_frame>{hand_parent}</socket_parent_frame>
          <socket_child_frame>/bodyset/hand</socket_child_frame>
          <coordinates>
            <Coordinate name="wrist_flexion"><default_value>0</default_value><range>-1 1</range></Coordinate>
          </coordinates>
          <SpatialTransform>
            <TransformAxis name="rotation1">
              <coordinates>wrist_flexion</coordinates>
              <axis>0 0 1</axis>
              {wrist_axis}
            </TransformAxis>
          </SpatialTransform>
        </CustomJoint>
      </objects>
    </JointSet>
    <MarkerSet name="markerset">
      <objects>
        <Marker name="TIP"><socket_parent_frame>/bodyset/hand</socket_parent_frame><location>0 -0.1 0</location></Marker>
      </objects>
    </MarkerSet>
  </Model>
</OpenSimDocument>
"#
    )
}

const PIN: &str = r#"<PinJoint name="shoulder">
          <socket_parent_frame>/ground</socket_parent_frame>
          <socket_child_frame>/bodyset/arm</socket_child_frame>
          <coordinates><Coordinate name="shoulder_flexion"><range>-2 2</range></Coordinate></coordinates>
        </PinJoint>"#;
const LINEAR: &str = r#"<LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction>"#;
const HAND_PARENT: &str = "/bodyset/arm";
const IMU_FRAME: &str = "/bodyset/arm/arm_imu";

#[test]
fn the_small_model_loads() {
    let m = import_osim(&small(PIN, LINEAR, HAND_PARENT, IMU_FRAME), &[]).unwrap();
    assert_eq!(m.model.velocity_names(), ["shoulder_flexion", "wrist_flexion"]);
    assert_eq!(m.model.gravity, Vec3::new(0.0, -9.81, 0.0));
    assert_eq!(m.imus, [OsimImu { name: "arm_imu_sensor".into(), frame: "arm_imu".into() }]);
    assert_eq!(m.markers, ["TIP"]);
    assert_eq!((m.model.lower_limits[0], m.model.upper_limits[1]), (-2.0, 1.0));
    m.model.frame_id("arm_imu").unwrap();
    assert!(m.model.warnings.is_empty(), "{:?}", m.model.warnings);
}

fn bad(text: &str) -> String {
    let e = parse_osim(text).unwrap_err().to_string();
    eprintln!("{e}");
    e
}

#[test]
fn unsupported_joint_type_is_named() {
    let joint = PIN.replace("PinJoint", "EllipsoidJoint");
    let e = bad(&small(&joint, LINEAR, HAND_PARENT, IMU_FRAME));
    assert!(e.contains("EllipsoidJoint 'shoulder' (line "), "{e}");
    assert!(e.contains("unsupported joint type"), "{e}");
}

#[test]
fn spline_coupler_is_named() {
    let spline = r#"<SimmSpline name="function"><x> 0 1</x><y> 0 1</y></SimmSpline>"#;
    let e = bad(&small(PIN, spline, HAND_PARENT, IMU_FRAME));
    assert!(e.contains("SimmSpline 'function' (line "), "{e}");
    assert!(e.contains("coupler"), "{e}");
    // A scaled coordinate is a coupler too.
    let scaled = r#"<LinearFunction name="function"><coefficients> 0.5 0</coefficients></LinearFunction>"#;
    let e = bad(&small(PIN, scaled, HAND_PARENT, IMU_FRAME));
    assert!(e.contains("TransformAxis 'rotation1'") && e.contains("slope 0.5"), "{e}");
}

#[test]
fn missing_body_is_named() {
    let e = bad(&small(PIN, LINEAR, "/bodyset/forearm", IMU_FRAME));
    assert!(e.contains("CustomJoint 'wrist' (line "), "{e}");
    assert!(e.contains("unknown frame '/bodyset/forearm'"), "{e}");
}

#[test]
fn unknown_frame_path_is_named() {
    let e = bad(&small(PIN, LINEAR, HAND_PARENT, "/bodyset/arm/arm_imu2"));
    assert!(e.contains("IMU 'arm_imu_sensor' (line 5)"), "{e}");
    assert!(e.contains("unknown frame '/bodyset/arm/arm_imu2'") && e.contains("/bodyset/arm/arm_imu?"), "{e}");
}

#[test]
fn malformed_xml_names_the_element() {
    let text = small(PIN, LINEAR, HAND_PARENT, IMU_FRAME);
    // Truncated inside the second body.
    let cut = &text[..text.find("<mass>0.5").unwrap()];
    let e = bad(cut);
    assert!(e.contains("cannot read OpenSim model") && e.contains("<Body name=\"hand\"> opened at line 23"), "{e}");
    // A mismatched close tag.
    let e = bad(&text.replace("</Body>\n        <Body name=\"hand\">", "</Bdy>\n        <Body name=\"hand\">"));
    assert!(e.contains("expected 'Body' tag, not 'Bdy'"), "{e}");
}

#[test]
fn constraints_and_locked_and_prescribed() {
    let text = small(PIN, LINEAR, HAND_PARENT, IMU_FRAME);
    let with_constraint = text.replace(
        "<MarkerSet",
        r#"<ConstraintSet name="constraintset"><objects><WeldConstraint name="weld1"/></objects></ConstraintSet>
    <MarkerSet"#,
    );
    let e = bad(&with_constraint);
    assert!(e.contains("WeldConstraint 'weld1' (line ") && e.contains("constraints are not supported"), "{e}");
    // A locked coordinate becomes a fixed joint at its default value.
    let locked = text
        .replace("<range>-2 2</range>", "<range>-2 2</range><default_value>0.3</default_value><locked>true</locked>");
    let m = parse_osim(&locked).unwrap();
    assert_eq!(m.velocity_names(), ["wrist_flexion"]);
    let free = parse_osim(&text).unwrap();
    let (mut d1, mut d2) = (Data::new(&m), Data::new(&free));
    forward_kinematics(&m, &mut d1, &[0.2]).unwrap();
    forward_kinematics(&free, &mut d2, &[0.3, 0.2]).unwrap();
    let tip = |mm: &Model, d: &Data| frame_placement(mm, d, mm.frame_id("TIP").unwrap()).unwrap().translation;
    assert!((tip(&m, &d1) - tip(&free, &d2)).amax() < 1e-15);
    // A prescribed time function is refused; a prescribed constant is fixed.
    let prescribed = text.replace(
        "<range>-2 2</range>",
        "<range>-2 2</range><prescribed>true</prescribed><prescribed_function><Sine name=\"f\"/></prescribed_function>",
    );
    let e = bad(&prescribed);
    assert!(e.contains("Sine 'f'"), "{e}");
    // An OpenSim 3 file.
    let e = bad(&text.replace("Version=\"40600\"", "Version=\"30000\""));
    assert!(e.contains("OpenSim 3.x"), "{e}");
}

#[test]
fn ignored_components_give_one_warning() {
    let text = small(PIN, LINEAR, HAND_PARENT, IMU_FRAME).replace(
        "<MarkerSet",
        r#"<ForceSet name="forceset"><objects><Thelen2003Muscle name="m1"/><Thelen2003Muscle name="m2"/><CoordinateActuator name="a"/></objects></ForceSet>
    <MarkerSet"#,
    ).replace("<mass>1</mass>", "<attached_geometry><Mesh name=\"g\"><mesh_file>arm.vtp</mesh_file></Mesh></attached_geometry><mass>1</mass>");
    let m = parse_osim(&text).unwrap();
    assert_eq!(m.warnings.len(), 1, "{:?}", m.warnings);
    let w = &m.warnings[0];
    assert!(
        w.contains("3 forces (1 CoordinateActuator, 2 Thelen2003Muscle)") && w.contains("1 geometry (1 Mesh)"),
        "{w}"
    );
}
