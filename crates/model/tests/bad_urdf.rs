//! Bad models are rejected with an error that names the element; nothing panics.
#![allow(clippy::unwrap_used)]

use kinefuse_model::*;

const INERTIAL: &str =
    r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;

fn robot(body: &str) -> String {
    format!(r#"<robot name="r">{body}</robot>"#)
}
fn err(text: &str) -> String {
    match parse_urdf(text) {
        Ok(_) => panic!("accepted a bad URDF:\n{text}"),
        Err(e) => e.to_string(),
    }
}
fn link(name: &str) -> String {
    format!(r#"<link name="{name}">{INERTIAL}</link>"#)
}
fn joint(name: &str, kind: &str, parent: &str, child: &str) -> String {
    format!(
        r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#
    )
}

#[test]
fn unsupported_joint_types_name_the_joint() {
    for kind in ["planar", "floating", "spherical"] {
        let e = err(&robot(&format!(r#"<link name="w"/>{}{}"#, link("a"), joint("hip", kind, "w", "a"))));
        assert!(e.contains("'hip'") && e.contains(kind), "{e}");
    }
}

#[test]
fn massless_moving_subtree_is_a_missing_inertial() {
    let e = err(&robot(&format!(r#"<link name="w"/><link name="a"/>{}"#, joint("j1", "revolute", "w", "a"))));
    assert!(e.contains("'j1'") && e.contains("'a'") && e.contains("inertial"), "{e}");
    // A massless intermediate link is fine when something below it has mass.
    let ok = robot(&format!(
        r#"<link name="w"/><link name="a"/>{}{}{}"#,
        link("b"),
        joint("j1", "revolute", "w", "a"),
        joint("j2", "revolute", "a", "b")
    ));
    parse_urdf(&ok).unwrap();
}

#[test]
fn dangling_links_cycles_and_duplicates() {
    let e = err(&robot(&format!(r#"<link name="w"/>{}{}"#, link("a"), joint("j", "revolute", "ghost", "a"))));
    assert!(e.contains("'j'") && e.contains("parent") && e.contains("'ghost'"), "{e}");
    let e = err(&robot(&format!(r#"<link name="w"/>{}{}"#, link("a"), joint("j", "revolute", "w", "nobody"))));
    assert!(e.contains("child") && e.contains("'nobody'"), "{e}");
    // a → b → a (plus a separate root): a loop.
    let e = err(&robot(&format!(
        r#"<link name="w"/>{}{}{}{}"#,
        link("a"),
        link("b"),
        joint("j1", "revolute", "a", "b"),
        joint("j2", "revolute", "b", "a")
    )));
    assert!(e.contains("loop"), "{e}");
    let e = err(&robot(&format!(
        r#"<link name="w"/>{}{}{}"#,
        link("a"),
        joint("j1", "revolute", "w", "a"),
        joint("j2", "fixed", "w", "a")
    )));
    assert!(e.contains("'a'") && e.contains("two joints"), "{e}");
    let e = err(&robot(&format!(r#"<link name="w"/>{}{}"#, link("a"), link("a"))));
    assert!(e.contains("duplicate link name 'a'"), "{e}");
    let e =
        err(&robot(&format!(r#"<link name="w"/><link name="v"/>{}{}"#, link("a"), joint("j", "revolute", "w", "a"))));
    assert!(e.contains("exactly one root"), "{e}");
}

#[test]
fn non_physical_inertia_names_the_link() {
    let bad = r#"<link name="a"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0.5" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>"#;
    let e = err(&robot(&format!(r#"<link name="w"/>{bad}{}"#, joint("j", "revolute", "w", "a"))));
    assert!(e.contains("link 'a'") && e.contains("positive semi-definite"), "{e}");
    let neg = r#"<link name="a"><inertial><mass value="-2"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>"#;
    let e = err(&robot(&format!(r#"<link name="w"/>{neg}{}"#, joint("j", "revolute", "w", "a"))));
    assert!(e.contains("link 'a'") && e.contains("negative mass"), "{e}");
    // A zero rotational inertia with a mass (a point mass, as in the TCMA iiwa7_markers model) is allowed.
    let point = r#"<link name="a"><inertial><origin xyz="0 0 -1"/><mass value="1"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>"#;
    parse_urdf(&robot(&format!(r#"<link name="w"/>{point}{}"#, joint("j", "revolute", "w", "a")))).unwrap();
}

#[test]
fn zero_axis_mimic_and_malformed_xml() {
    let j = r#"<joint name="j" type="revolute"><parent link="w"/><child link="a"/><axis xyz="0 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#;
    let e = err(&robot(&format!(r#"<link name="w"/>{}{j}"#, link("a"))));
    assert!(e.contains("'j'") && e.contains("axis"), "{e}");
    let m = r#"<joint name="m" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="j1"/></joint>"#;
    let e =
        err(&robot(&format!(r#"<link name="w"/>{}{}{}{m}"#, link("a"), link("b"), joint("j1", "revolute", "w", "a"))));
    assert!(e.contains("'m'") && e.contains("mimic"), "{e}");
    let e = err(r#"<robot name="r"><link name="w"></robot>"#);
    assert!(e.contains("cannot read URDF"), "{e}");
    let e = load_urdf("/nonexistent/robot.urdf").unwrap_err().to_string();
    assert!(e.contains("/nonexistent/robot.urdf"), "{e}");
}

#[test]
fn unknown_frame_and_joint_names_suggest_close_ones() {
    let m = parse_urdf(&robot(&format!(
        r#"<link name="w"/>{}{}"#,
        link("imu_upper"),
        joint("q1", "revolute", "w", "imu_upper")
    )))
    .unwrap();
    let e = m.frame_id("imu_uper").unwrap_err().to_string();
    assert!(e.contains("unknown frame 'imu_uper'") && e.contains("imu_upper"), "{e}");
    let e = m.joint_id("q2").unwrap_err().to_string();
    assert!(e.contains("'q2'") && e.contains("q1"), "{e}");
}

#[test]
fn wrong_argument_lengths_are_errors() {
    let m =
        parse_urdf(&robot(&format!(r#"<link name="w"/>{}{}"#, link("a"), joint("q1", "revolute", "w", "a")))).unwrap();
    let mut d = Data::new(&m);
    let e = rnea(&m, &mut d, &[0.0, 1.0], &[0.0], &[0.0]).unwrap_err().to_string();
    assert!(e.contains("q: expected length 1, got 2"), "{e}");
    assert!(aba(&m, &mut d, &[0.0], &[0.0], &[]).is_err());
    assert!(frame_placement(&m, &d, 99).is_err());
}

#[test]
fn locked_joints_become_fixed_at_their_position() {
    let urdf = robot(&format!(
        r#"<link name="w"/>{}{}{}{}"#,
        link("a"),
        link("b"),
        joint("j1", "revolute", "w", "a"),
        joint("j2", "revolute", "a", "b")
    ));
    let full = parse_urdf(&urdf).unwrap();
    let mut r = urdf_rs::read_from_string(&urdf).unwrap();
    lock_joints(&mut r, &[("j2".to_string(), 0.7)]).unwrap();
    let locked = Model::try_from(&r).unwrap();
    assert_eq!(locked.velocity_names(), ["j1"]);
    // Same kinematics and dynamics as the full model with q2 = 0.7, q̇2 = q̈2 = 0.
    let mut d_full = Data::new(&full);
    let mut d_lock = Data::new(&locked);
    forward_kinematics(&full, &mut d_full, &[0.3, 0.7]).unwrap();
    forward_kinematics(&locked, &mut d_lock, &[0.3]).unwrap();
    let fb = frame_placement(&full, &d_full, full.frame_id("b").unwrap()).unwrap();
    let lb = frame_placement(&locked, &d_lock, locked.frame_id("b").unwrap()).unwrap();
    assert!((fb.translation - lb.translation).norm() < 1e-12 && (fb.rotation - lb.rotation).norm() < 1e-12);
    let tf = rnea(&full, &mut d_full, &[0.3, 0.7], &[0.5, 0.0], &[1.0, 0.0]).unwrap()[0];
    let tl = rnea(&locked, &mut d_lock, &[0.3], &[0.5], &[1.0]).unwrap()[0];
    assert!((tf - tl).abs() < 1e-12, "{tf} vs {tl}");
    let e = lock_joints(&mut r, &[("j9".to_string(), 0.0)]).unwrap_err().to_string();
    assert!(e.contains("'j9'"), "{e}");
}
