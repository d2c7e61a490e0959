//! OpenSim 4.x `.osim` → [`Model`] conversion (once; the hot path never sees XML).
//!
//! The supported subset, the joint order and the frame names are documented on [`load_osim`].

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

use nalgebra::SymmetricEigen;
use roxmltree::{Document, Node};

use crate::error::{ModelError, close_names};
use crate::model::{JointIndex, JointModel, JointParams, Model, ModelBuilder};
use crate::spatial::{Inertia, Mat3, Se3, Vec3};
use crate::urdf::check_no_massless_subtree;

/// OpenSim's default gravity when the model has no `<gravity>`.
const OPENSIM_DEFAULT_GRAVITY: [f64; 3] = [0.0, -9.80665, 0.0];

/// An `.osim` model and what the import knows beyond the [`Model`].
#[derive(Clone, Debug)]
pub struct OsimModel {
    /// The multibody model.
    pub model: Model,
    /// Every coordinate in OpenSim `CoordinateSet` order (joints in `JointSet` order, each joint's
    /// `<coordinates>` in file order), movable or not.
    pub coordinates: Vec<OsimCoordinate>,
    /// `IMU` components in file order.
    pub imus: Vec<OsimImu>,
    /// Marker frame names in file order (duplicates merged).
    pub markers: Vec<String>,
}

/// One OpenSim coordinate.
#[derive(Clone, Debug, PartialEq)]
pub struct OsimCoordinate {
    /// Coordinate name (= the model joint's name when it is movable).
    pub name: String,
    /// The OpenSim joint it belongs to.
    pub joint: String,
    /// `default_value`, rad or m.
    pub default_value: f64,
    /// `range`, rad or m.
    pub range: [f64; 2],
    /// `Some(q)` when the coordinate is fixed in the model (locked, prescribed constant or locked by the
    /// caller) at `q`.
    pub fixed: Option<f64>,
}

/// One OpenSim `IMU` component.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OsimImu {
    /// Component name (e.g. `pelvis_imu_sensor`).
    pub name: String,
    /// The model frame its `socket_frame` names (e.g. `pelvis_imu`).
    pub frame: String,
}

/// Loads an OpenSim 4 `.osim` file.
///
/// # Supported subset
///
/// The subset that gait and upper-body models use. Anything else that changes the kinematics or the mass
/// distribution is an [`ModelError::Osim`] naming the element (type, name, line); what does not
/// (muscles and other forces, geometry, wrap objects, contact geometry, controllers, probes) is ignored with
/// **one** warning in [`Model::warnings`] that counts what was left out.
///
/// * **Bodies**: `mass`, `mass_center`, `inertia` = `Ixx Iyy Izz Ixy Ixz Iyz` about the mass centre in body
///   axes (tensor entries, as URDF's). Every body keeps its OpenSim name as a frame.
/// * **Frames**: `PhysicalOffsetFrame` (`translation` in the parent frame; `orientation` = body-fixed
///   X-Y-Z Euler angles, `R = Rx(a) Ry(b) Rz(c)`), on a body, on ground, on another offset frame or inside a
///   joint's `<frames>`. Socket paths resolve as OpenSim does, relative to the component owning the socket
///   (`..`, `pelvis_offset` inside a joint) or absolute (`/bodyset/femur_r`, `/ground`); a relative path that
///   does not resolve is tried from the model root. **Every offset frame becomes a named frame**: a frame of
///   a body (IMU frames, …) keeps its name, a frame of a joint is named `<joint>/<frame>` (joint frames are
///   often called alike, e.g. `pelvis_offset` in both `ground_pelvis` and `hip_r`).
/// * **Joints**: `CustomJoint`, `PinJoint` (rotation about Z of the joint frames), `SliderJoint` (translation
///   along X), `WeldJoint`, `BallJoint` and `GimbalJoint` (body-fixed X-Y-Z rotations), `UniversalJoint`
///   (X, then the new Y), `FreeJoint` (translation along the parent frame's X, Y, Z, then body-fixed X-Y-Z
///   rotations: Simbody's Euler-angle Free mobilizer). `reverse` joints and kinematic loops are refused.
///   Checked against OpenSim-equivalent URDFs: `CustomJoint`, `PinJoint`, `WeldJoint` and a fully locked
///   `FreeJoint` (`crates/model/tests/osim.rs`); the other types follow Simbody's mobilizer definitions and
///   have no OpenSim reference in the repository yet.
/// * **`CustomJoint`**: every `TransformAxis` function is a `LinearFunction` of one coordinate with slope
///   ±1 and any intercept, or a `Constant` (no coordinate); no function = `LinearFunction(1, 0)` with a
///   coordinate, `Constant(0)` without (as OpenSim). The rotation axes are body-fixed successive rotations
///   about their axes in order, the translations run along the parent (F) frame axes and are applied first:
///   `X_FM = (R1 R2 R3, Σ q_t axis_t)` (checked numerically against OpenSim on `data/human_opensim`).
///   Splines (`SimmSpline`, `NaturalCubicSpline`, `PiecewiseLinearFunction`, …), `MultiplierFunction`,
///   `PolynomialFunction`, axes driven by several coordinates, a coordinate driving two axes, a slope other
///   than ±1 and collinear axes are refused.
/// * **Coordinates**: `default_value`, `range` (→ position limits; `clamped` is not read: the estimator
///   clamps to the range), `locked` (→ a fixed joint at `default_value`, like
///   [`load_urdf_locked`](crate::load_urdf_locked)), `prescribed` with a `Constant` function (→ fixed at that
///   value; a time-varying prescribed function is refused).
/// * **Model**: `gravity` (default OpenSim's `(0, −9.80665, 0)`), `IMU` components (their `socket_frame` must
///   resolve; the frame is already a named frame), `Marker`s of every `MarkerSet` and of `<components>` (a
///   fixed frame named after the marker at `location` in its `socket_parent_frame`; copies with the same
///   name and placement are merged). `ConstraintSet` entries and `*Constraint` components are refused.
///
/// # Joint order and names
///
/// Each multi-DoF joint becomes a chain of 1-DoF model joints named after its coordinates, through
/// massless intermediate bodies `<joint>_dummy<k>` (k = 1, 2, … after the k-th movable coordinate), the way
/// `data/human_opensim/human38.urdf` does. Joints are taken depth-first from ground, a body's child joints in
/// `JointSet` (file) order; inside a joint the translations come first (`translation1..3`, then
/// `rotation1..3` for a `CustomJoint`; `FreeJoint`: x, y, z, then the rotations). This is the model's state
/// order: deterministic, but not OpenSim's `CoordinateSet` order ([`OsimModel::coordinates`] has that).
///
/// The last 1-DoF joint of an OpenSim joint has the child body's axes when the child frame has the body's
/// origin (then the joint frame *is* the body frame, as in a URDF; a `PinJoint` whose frames are rotated to
/// put Z on the knee axis becomes a revolute about that axis in body coordinates); otherwise its frame is
/// the child offset frame (`<joint>/<frame>`) and the body a fixed frame on it (as `pendulum.urdf`'s
/// `<body>_osim_body`).
pub fn load_osim(path: impl AsRef<Path>) -> Result<Model, ModelError> {
    load_osim_locked(path, &[])
}

/// Parses `.osim` text.
pub fn parse_osim(text: &str) -> Result<Model, ModelError> {
    import_osim(text, &[]).map(|m| m.model)
}

/// Loads an `.osim` file with some more coordinates **locked**: each `(coordinate, q)` becomes a fixed joint
/// at `q` (rad or m), as [`load_urdf_locked`](crate::load_urdf_locked) does for URDF joints. A coordinate
/// the file already locks may be given too (its value is then `q`).
pub fn load_osim_locked(path: impl AsRef<Path>, locked: &[(String, f64)]) -> Result<Model, ModelError> {
    load_osim_detailed(path, locked).map(|m| m.model)
}

/// [`load_osim_locked`] returning the coordinates, IMUs and markers too.
pub fn load_osim_detailed(path: impl AsRef<Path>, locked: &[(String, f64)]) -> Result<OsimModel, ModelError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path)
        .map_err(|e| ModelError::OsimParse { path: path.to_path_buf(), message: e.to_string() })?;
    import(&text, locked, path)
}

/// Parses `.osim` text with extra locked coordinates, returning the coordinates, IMUs and markers too.
pub fn import_osim(text: &str, locked: &[(String, f64)]) -> Result<OsimModel, ModelError> {
    import(text, locked, Path::new("<string>"))
}

fn import(text: &str, locked: &[(String, f64)], path: &Path) -> Result<OsimModel, ModelError> {
    let opts = roxmltree::ParsingOptions { allow_dtd: true, ..roxmltree::ParsingOptions::default() };
    let doc = Document::parse_with_options(text, opts)
        .map_err(|e| ModelError::OsimParse { path: path.to_path_buf(), message: xml_error_message(text, &e) })?;
    let mut r = Reader::default();
    r.read_document(&doc)?;
    r.build(locked)
}

// ---------------------------------------------------------------------------------------------------------
// XML helpers
// ---------------------------------------------------------------------------------------------------------

fn line(node: Node) -> u32 {
    node.document().text_pos_at(node.range().start).row
}

/// `Type 'name' (line N)`.
fn describe(node: Node) -> String {
    match node.attribute("name") {
        Some(n) => format!("{} '{}' (line {})", node.tag_name().name(), n, line(node)),
        None => format!("{} (line {})", node.tag_name().name(), line(node)),
    }
}

fn err(node: Node, reason: impl Into<String>) -> ModelError {
    ModelError::Osim { element: describe(node), reason: reason.into() }
}

/// `e` with `context` appended to its element (`SimmSpline 'f' (line 9) in TransformAxis 'rotation1' …`).
fn within(e: ModelError, context: &str) -> ModelError {
    match e {
        ModelError::Osim { element, reason } => ModelError::Osim { element: format!("{element} {context}"), reason },
        e => e,
    }
}

fn elements<'a, 'i>(node: Node<'a, 'i>) -> impl Iterator<Item = Node<'a, 'i>> {
    node.children().filter(Node::is_element)
}

fn child<'a, 'i>(node: Node<'a, 'i>, tag: &str) -> Option<Node<'a, 'i>> {
    elements(node).find(|c| c.tag_name().name() == tag)
}

/// All text directly inside an element, trimmed.
fn text_of(node: Node) -> String {
    let s: String = node.children().filter(Node::is_text).filter_map(|t| t.text()).collect();
    s.trim().to_string()
}

fn prop_text(node: Node, tag: &str) -> Option<String> {
    child(node, tag).map(text_of)
}

fn numbers(node: Node, tag: &str, text: &str, n: usize) -> Result<Vec<f64>, ModelError> {
    let v: Result<Vec<f64>, _> = text.split_whitespace().map(str::parse::<f64>).collect();
    match v {
        Ok(v) if v.len() == n => Ok(v),
        _ => Err(err(node, format!("<{tag}>: expected {n} numbers, found '{text}'"))),
    }
}

fn finite(node: Node, tag: &str, v: &[f64]) -> Result<(), ModelError> {
    if v.iter().all(|x| x.is_finite()) { Ok(()) } else { Err(err(node, format!("<{tag}>: non-finite value in {v:?}"))) }
}

fn prop_vec3(node: Node, tag: &str, default: [f64; 3]) -> Result<Vec3, ModelError> {
    let v = match prop_text(node, tag) {
        Some(t) => numbers(node, tag, &t, 3)?,
        None => default.to_vec(),
    };
    finite(node, tag, &v)?;
    Ok(Vec3::new(v[0], v[1], v[2]))
}

fn prop_f64(node: Node, tag: &str) -> Result<Option<f64>, ModelError> {
    match prop_text(node, tag) {
        Some(t) => {
            let v = numbers(node, tag, &t, 1)?[0];
            finite(node, tag, &[v])?;
            Ok(Some(v))
        }
        None => Ok(None),
    }
}

fn prop_bool(node: Node, tag: &str, default: bool) -> Result<bool, ModelError> {
    match prop_text(node, tag).as_deref().map(str::to_ascii_lowercase).as_deref() {
        None => Ok(default),
        Some("true" | "1") => Ok(true),
        Some("false" | "0") => Ok(false),
        Some(other) => Err(err(node, format!("<{tag}>: expected true or false, found '{other}'"))),
    }
}

fn rot_x(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    Mat3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

fn rot_y(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    Mat3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

fn rot_z(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// OpenSim `orientation`: body-fixed X-Y-Z Euler angles.
fn body_fixed_xyz(o: &Vec3) -> Mat3 {
    rot_x(o.x) * rot_y(o.y) * rot_z(o.z)
}

/// A unit axis, snapped exactly onto ±x, ±y, ±z when within 1e-12 (so `+x/+y/+z` take the fast paths).
fn snap_axis(a: Vec3) -> Vec3 {
    let a = a.normalize();
    for i in 0..3 {
        for sign in [1.0, -1.0] {
            // Built from +0.0 entries, so the summary prints no "-0.000".
            let mut e = Vec3::zeros();
            e[i] = sign;
            if (a - e).amax() < 1e-12 {
                return e;
            }
        }
    }
    a
}

/// Context for an XML error: the innermost element open at the error (or at the end of a truncated file).
fn xml_error_message(text: &str, e: &roxmltree::Error) -> String {
    let eof = matches!(e, roxmltree::Error::UnexpectedEndOfStream | roxmltree::Error::UnclosedRootNode);
    let limit = if eof {
        text.len()
    } else {
        let p = e.pos();
        let mut offset = 0usize;
        for (i, l) in text.split_inclusive('\n').enumerate() {
            if i + 1 == p.row as usize {
                offset += l.char_indices().nth(p.col.saturating_sub(1) as usize).map_or(l.len(), |(k, _)| k);
                break;
            }
            offset += l.len();
        }
        offset
    };
    let open = open_elements(&text[..limit.min(text.len())]);
    let inside = open.last().map(|(tag, name, ln)| match name {
        Some(n) => format!("<{tag} name=\"{n}\"> opened at line {ln}"),
        None => format!("<{tag}> opened at line {ln}"),
    });
    match (eof, inside) {
        (true, Some(i)) => format!("{e}: the file ends inside {i} (truncated?)"),
        (false, Some(i)) => format!("{e}, inside {i}"),
        (_, None) => e.to_string(),
    }
}

/// Elements still open at the end of `text`: (tag, name attribute, line), outermost first.
fn open_elements(text: &str) -> Vec<(String, Option<String>, usize)> {
    let mut stack: Vec<(String, Option<String>, usize)> = Vec::new();
    let b = text.as_bytes();
    let mut i = 0usize;
    let line_at = |k: usize| text[..k].bytes().filter(|&c| c == b'\n').count() + 1;
    let skip_to = |from: usize, pat: &str| text[from..].find(pat).map_or(text.len(), |k| from + k + pat.len());
    while let Some(k) = text[i..].find('<') {
        let s = i + k;
        let rest = &text[s..];
        if rest.starts_with("<!--") {
            i = skip_to(s, "-->");
        } else if rest.starts_with("<![CDATA[") {
            i = skip_to(s, "]]>");
        } else if rest.starts_with("<?") {
            i = skip_to(s, "?>");
        } else if rest.starts_with("<!") {
            i = skip_to(s, ">");
        } else if rest.starts_with("</") {
            stack.pop();
            i = skip_to(s, ">");
        } else {
            // Find the end of the tag, outside quotes.
            let mut j = s + 1;
            let mut quote: Option<u8> = None;
            while j < b.len() {
                match (quote, b[j]) {
                    (None, b'"' | b'\'') => quote = Some(b[j]),
                    (Some(q), c) if c == q => quote = None,
                    (None, b'>') => break,
                    _ => {}
                }
                j += 1;
            }
            let tag_text = &text[s + 1..j.min(text.len())];
            let tag: String = tag_text.chars().take_while(|c| !c.is_whitespace() && *c != '/' && *c != '>').collect();
            let self_closing = j < b.len() && j > s && b[j - 1] == b'/';
            if !self_closing && !tag.is_empty() {
                let name = tag_text.split("name=").nth(1).and_then(|r| {
                    let q = r.chars().next()?;
                    r[1..].split(q).next().map(str::to_string)
                });
                stack.push((tag, name, line_at(s)));
            }
            i = (j + 1).min(text.len());
        }
    }
    stack
}

// ---------------------------------------------------------------------------------------------------------
// Reading the document into definitions
// ---------------------------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum FrameRef {
    Ground,
    Body(usize),
    Offset(usize),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Base {
    Ground,
    Body(usize),
}

#[derive(Debug)]
struct BodyDef {
    name: String,
    element: String,
    mass: f64,
    com: Vec3,
    inertia_com: Mat3,
}

#[derive(Debug)]
struct OffsetDef {
    name: String,
    path: String,
    element: String,
    parent_socket: String,
    placement: Se3,
    /// The OpenSim joint owning it (`<frames>`), for the `<joint>/<frame>` name.
    joint: Option<String>,
}

#[derive(Clone, Debug)]
struct CoordDef {
    name: String,
    default_value: f64,
    range: [f64; 2],
    /// From the file: locked at the default, or prescribed by a constant.
    fixed: Option<f64>,
}

#[derive(Clone, Copy, Debug)]
enum Func {
    Linear { slope: f64, intercept: f64 },
    Constant(f64),
}

/// One elementary motion of a joint, in order.
#[derive(Clone, Debug)]
enum Step {
    /// A fixed transform.
    Fixed(Se3),
    /// Rotation (`prismatic = false`) or translation along a unit `axis` by `slope · q + intercept`.
    Coord { coord: usize, prismatic: bool, axis: Vec3, slope: f64, intercept: f64 },
}

#[derive(Debug)]
struct JointDef {
    name: String,
    element: String,
    path: String,
    parent_socket: String,
    child_socket: String,
    coords: Vec<CoordDef>,
    steps: Vec<Step>,
}

#[derive(Debug)]
struct MarkerDef {
    name: String,
    path: String,
    element: String,
    parent_socket: String,
    location: Vec3,
}

#[derive(Debug)]
struct ImuDef {
    name: String,
    path: String,
    element: String,
    frame_socket: String,
}

#[derive(Debug, Default)]
struct Reader {
    model_name: String,
    ground_name: String,
    gravity: Option<Vec3>,
    bodies: Vec<BodyDef>,
    offsets: Vec<OffsetDef>,
    joints: Vec<JointDef>,
    markers: Vec<MarkerDef>,
    imus: Vec<ImuDef>,
    /// Absolute component path → frame.
    frames: HashMap<String, FrameRef>,
    /// Category → element type → count.
    ignored: BTreeMap<&'static str, BTreeMap<String, usize>>,
}

fn join_path(owner: &str, name: &str) -> String {
    format!("{owner}/{name}")
}

/// Resolves `rel` against the component at `from` (both `/`-separated; `..` = owner).
fn normalize(from: &str, rel: &str) -> String {
    let mut parts: Vec<&str> = if rel.starts_with('/') { Vec::new() } else { from.split('/').collect() };
    for seg in rel.split('/') {
        match seg {
            "" | "." => {}
            ".." => {
                parts.pop();
            }
            s => parts.push(s),
        }
    }
    let parts: Vec<&str> = parts.into_iter().filter(|s| !s.is_empty()).collect();
    format!("/{}", parts.join("/"))
}

fn ignored_set_category(tag: &str) -> Option<&'static str> {
    match tag {
        "ForceSet" => Some("forces"),
        "ControllerSet" => Some("controllers"),
        "ProbeSet" => Some("probes"),
        "ContactGeometrySet" => Some("contact geometry"),
        "WrapObjectSet" => Some("wrap objects"),
        _ => None,
    }
}

impl Reader {
    fn ignore(&mut self, category: &'static str, kind: &str) {
        *self.ignored.entry(category).or_default().entry(kind.to_string()).or_default() += 1;
    }

    fn register(&mut self, node: Node, path: &str, f: FrameRef) -> Result<(), ModelError> {
        if self.frames.insert(path.to_string(), f).is_some() {
            return Err(err(node, format!("a second component at path '{path}' (names must be unique)")));
        }
        Ok(())
    }

    fn read_document(&mut self, doc: &Document) -> Result<(), ModelError> {
        let root = doc.root_element();
        if root.tag_name().name() != "OpenSimDocument" {
            return Err(err(root, "not an OpenSim model: the root element must be <OpenSimDocument>"));
        }
        if let Some(v) = root.attribute("Version") {
            match v.trim().parse::<u32>() {
                Ok(n) if n < 40000 => {
                    return Err(err(
                        root,
                        format!(
                            "Version {n} is an OpenSim 3.x file; only OpenSim 4 files (Version >= 40000) are \
                             read: open and save it in OpenSim 4 to convert it"
                        ),
                    ));
                }
                Ok(_) => {}
                Err(_) => return Err(err(root, format!("Version '{v}' is not a number"))),
            }
        }
        let Some(model) = child(root, "Model") else {
            return Err(err(root, "no <Model> element"));
        };
        self.model_name = model.attribute("name").unwrap_or("osim").to_string();
        self.ground_name = "ground".to_string();
        let mut has_ground = false;
        for c in elements(model) {
            let tag = c.tag_name().name();
            match tag {
                "gravity" => self.gravity = Some(prop_vec3(model, "gravity", OPENSIM_DEFAULT_GRAVITY)?),
                "length_units" => {
                    let u = text_of(c);
                    if !matches!(u.to_ascii_lowercase().as_str(), "" | "m" | "meter" | "meters" | "metre" | "metres") {
                        return Err(err(c, format!("length units '{u}': only meters are supported")));
                    }
                }
                "force_units" => {
                    let u = text_of(c);
                    if !matches!(u.to_ascii_lowercase().as_str(), "" | "n" | "newton" | "newtons") {
                        return Err(err(c, format!("force units '{u}': only N is supported")));
                    }
                }
                "credits" | "publications" | "assembly_accuracy" | "validate_on_construction" => {}
                "components" => {
                    for k in elements(c) {
                        self.component(k, "")?;
                    }
                }
                "Ground" => {
                    has_ground = true;
                    self.component(c, "")?;
                }
                _ if elements(c).next().is_some() => self.component(c, "")?,
                _ => {}
            }
        }
        if !has_ground {
            self.frames.insert("/ground".into(), FrameRef::Ground);
        }
        Ok(())
    }

    /// One component (or set) owned by the component at `owner`.
    fn component(&mut self, node: Node, owner: &str) -> Result<(), ModelError> {
        let tag = node.tag_name().name();
        let name = node.attribute("name").unwrap_or(tag).to_string();
        let path = join_path(owner, &name);
        match tag {
            "Ground" => {
                self.ground_name = name;
                self.register(node, &path, FrameRef::Ground)?;
                self.subcomponents(node, &path)?;
            }
            "Body" => {
                let i = self.bodies.len();
                self.bodies.push(read_body(node)?);
                self.register(node, &path, FrameRef::Body(i))?;
                self.subcomponents(node, &path)?;
            }
            "PhysicalOffsetFrame" => self.offset(node, &path, None)?,
            "Marker" => {
                let parent_socket = prop_text(node, "socket_parent_frame")
                    .ok_or_else(|| err(node, "no <socket_parent_frame> (the frame the marker is fixed to)"))?;
                let location = prop_vec3(node, "location", [0.0; 3])?;
                self.markers.push(MarkerDef {
                    name,
                    path: path.clone(),
                    element: describe(node),
                    parent_socket,
                    location,
                });
                self.subcomponents(node, &path)?;
            }
            "IMU" => {
                let frame_socket = prop_text(node, "socket_frame")
                    .ok_or_else(|| err(node, "no <socket_frame> (the frame the IMU is attached to)"))?;
                self.imus.push(ImuDef { name, path: path.clone(), element: describe(node), frame_socket });
                self.subcomponents(node, &path)?;
            }
            "ConstraintSet" => {
                if let Some(first) = child(node, "objects").and_then(|o| elements(o).next()) {
                    return Err(err(first, "constraints are not supported (the model must be a tree of joints)"));
                }
            }
            t if t.ends_with("Constraint") => {
                return Err(err(node, "constraints are not supported (the model must be a tree of joints)"));
            }
            t if t.ends_with("Joint") => self.joint(node, &path)?,
            t => {
                if let Some(objects) = child(node, "objects") {
                    if let Some(cat) = ignored_set_category(t) {
                        for o in elements(objects) {
                            self.ignore(cat, o.tag_name().name());
                        }
                    } else {
                        for o in elements(objects) {
                            self.component(o, &path)?;
                        }
                    }
                } else {
                    self.ignore("other components", t);
                }
            }
        }
        Ok(())
    }

    /// The `<components>`, `attached_geometry` and `WrapObjectSet` of a frame-like component.
    fn subcomponents(&mut self, node: Node, path: &str) -> Result<(), ModelError> {
        for c in elements(node) {
            match c.tag_name().name() {
                "components" => {
                    for k in elements(c) {
                        self.component(k, path)?;
                    }
                }
                "attached_geometry" => {
                    for g in elements(c) {
                        self.ignore("geometry", g.tag_name().name());
                    }
                }
                "WrapObjectSet" => {
                    for o in child(c, "objects").into_iter().flat_map(elements) {
                        self.ignore("wrap objects", o.tag_name().name());
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn offset(&mut self, node: Node, path: &str, joint: Option<&str>) -> Result<(), ModelError> {
        let parent_socket =
            prop_text(node, "socket_parent").ok_or_else(|| err(node, "no <socket_parent> (its parent frame)"))?;
        let t = prop_vec3(node, "translation", [0.0; 3])?;
        let o = prop_vec3(node, "orientation", [0.0; 3])?;
        let i = self.offsets.len();
        self.offsets.push(OffsetDef {
            name: node.attribute("name").unwrap_or("PhysicalOffsetFrame").to_string(),
            path: path.to_string(),
            element: describe(node),
            parent_socket,
            placement: Se3::new(body_fixed_xyz(&o), t),
            joint: joint.map(str::to_string),
        });
        self.register(node, path, FrameRef::Offset(i))?;
        self.subcomponents(node, path)
    }

    fn joint(&mut self, node: Node, path: &str) -> Result<(), ModelError> {
        let kind = node.tag_name().name();
        let name = node.attribute("name").unwrap_or(kind).to_string();
        if prop_bool(node, "reverse", false)? {
            return Err(err(node, "reversed joints (<reverse>true</reverse>) are not supported"));
        }
        let parent_socket = prop_text(node, "socket_parent_frame")
            .ok_or_else(|| err(node, "no <socket_parent_frame> (the joint's parent frame)"))?;
        let child_socket = prop_text(node, "socket_child_frame")
            .ok_or_else(|| err(node, "no <socket_child_frame> (the joint's child frame)"))?;
        let mut coords = Vec::new();
        for c in child(node, "coordinates").into_iter().flat_map(elements) {
            if c.tag_name().name() == "Coordinate" {
                coords.push(read_coordinate(c)?);
            }
        }
        let names: Vec<String> = coords.iter().map(|c| c.name.clone()).collect();
        let found = coords.len();
        let expect = |n: usize| -> Result<(), ModelError> {
            if found == n {
                Ok(())
            } else {
                Err(err(node, format!("a {kind} has {n} coordinate(s), the file lists {found} ({names:?})")))
            }
        };
        let coord = |i: usize, prismatic: bool, axis: Vec3| Step::Coord {
            coord: i,
            prismatic,
            axis,
            slope: 1.0,
            intercept: 0.0,
        };
        let (x, y, z) = (Vec3::x(), Vec3::y(), Vec3::z());
        let steps = match kind {
            "CustomJoint" => custom_joint_steps(node, &mut coords)?,
            "PinJoint" => {
                expect(1)?;
                vec![coord(0, false, z)]
            }
            "SliderJoint" => {
                expect(1)?;
                vec![coord(0, true, x)]
            }
            "WeldJoint" => {
                expect(0)?;
                vec![]
            }
            "BallJoint" | "GimbalJoint" => {
                expect(3)?;
                vec![coord(0, false, x), coord(1, false, y), coord(2, false, z)]
            }
            "UniversalJoint" => {
                expect(2)?;
                vec![coord(0, false, x), coord(1, false, y)]
            }
            "FreeJoint" => {
                expect(6)?;
                vec![
                    coord(3, true, x),
                    coord(4, true, y),
                    coord(5, true, z),
                    coord(0, false, x),
                    coord(1, false, y),
                    coord(2, false, z),
                ]
            }
            _ => {
                return Err(err(
                    node,
                    format!(
                        "unsupported joint type '{kind}' (supported: CustomJoint, PinJoint, SliderJoint, WeldJoint, \
                         BallJoint, GimbalJoint, UniversalJoint, FreeJoint)"
                    ),
                ));
            }
        };
        for f in child(node, "frames").into_iter().flat_map(elements) {
            if f.tag_name().name() == "PhysicalOffsetFrame" {
                let fname = f.attribute("name").unwrap_or("PhysicalOffsetFrame");
                self.offset(f, &join_path(path, fname), Some(&name))?;
            } else {
                self.ignore("other components", f.tag_name().name());
            }
        }
        self.joints.push(JointDef {
            name,
            element: describe(node),
            path: path.to_string(),
            parent_socket,
            child_socket,
            coords,
            steps,
        });
        self.subcomponents(node, path)
    }
}

fn read_body(node: Node) -> Result<BodyDef, ModelError> {
    let mass = prop_f64(node, "mass")?.ok_or_else(|| err(node, "no <mass>"))?;
    if mass < 0.0 {
        return Err(err(node, format!("negative mass {mass}")));
    }
    let com = prop_vec3(node, "mass_center", [0.0; 3])?;
    let i = match prop_text(node, "inertia") {
        Some(t) => numbers(node, "inertia", &t, 6)?,
        None => vec![0.0; 6],
    };
    finite(node, "inertia", &i)?;
    // [Ixx Iyy Izz Ixy Ixz Iyz], tensor entries about the mass centre in body axes.
    let inertia_com = Mat3::new(i[0], i[3], i[4], i[3], i[1], i[5], i[4], i[5], i[2]);
    Ok(BodyDef {
        name: node.attribute("name").unwrap_or("Body").to_string(),
        element: describe(node),
        mass,
        com,
        inertia_com,
    })
}

fn read_coordinate(node: Node) -> Result<CoordDef, ModelError> {
    let name = node.attribute("name").ok_or_else(|| err(node, "a Coordinate needs a name"))?.to_string();
    let default_value = prop_f64(node, "default_value")?.unwrap_or(0.0);
    let range = match prop_text(node, "range") {
        Some(t) => {
            let v = numbers(node, "range", &t, 2)?;
            if v.iter().any(|x| x.is_nan()) || v[0] > v[1] {
                return Err(err(node, format!("<range>: invalid range {v:?}")));
            }
            [v[0], v[1]]
        }
        None => [-10.0, 10.0],
    };
    let locked = prop_bool(node, "locked", false)?;
    let prescribed = prop_bool(node, "prescribed", false)?;
    let fixed = if prescribed {
        let f = child(node, "prescribed_function").and_then(|p| function_element(p));
        match f.map(read_function) {
            Some(Ok(Func::Constant(c))) => Some(c),
            Some(Err(e)) => return Err(within(e, &format!("in the prescribed_function of Coordinate '{name}'"))),
            Some(Ok(_)) | None => {
                return Err(err(
                    node,
                    "a prescribed coordinate is supported only with a Constant <prescribed_function> \
                     (it is then fixed at that value)",
                ));
            }
        }
    } else if locked {
        Some(default_value)
    } else {
        None
    };
    Ok(CoordDef { name, default_value, range, fixed })
}

/// The function element inside a `TransformAxis` or a `prescribed_function` (possibly wrapped in
/// `<function>`).
fn function_element<'a, 'i>(holder: Node<'a, 'i>) -> Option<Node<'a, 'i>> {
    let f = elements(holder).find(|c| !matches!(c.tag_name().name(), "coordinates" | "axis"))?;
    if f.tag_name().name() == "function" { elements(f).next() } else { Some(f) }
}

fn read_function(f: Node) -> Result<Func, ModelError> {
    match f.tag_name().name() {
        "LinearFunction" => {
            let t = prop_text(f, "coefficients").unwrap_or_else(|| "1 0".into());
            let c = numbers(f, "coefficients", &t, 2)?;
            finite(f, "coefficients", &c)?;
            Ok(Func::Linear { slope: c[0], intercept: c[1] })
        }
        "Constant" => Ok(Func::Constant(prop_f64(f, "value")?.unwrap_or(0.0))),
        other => Err(err(
            f,
            format!(
                "function type '{other}' is not supported (a coupler: only LinearFunction of one coordinate with \
                 slope ±1, or Constant)"
            ),
        )),
    }
}

/// The steps of a `CustomJoint`: `translation1..3` along the parent frame, then `rotation1..3`, body-fixed.
fn custom_joint_steps(node: Node, coords: &mut Vec<CoordDef>) -> Result<Vec<Step>, ModelError> {
    let st = child(node, "SpatialTransform").ok_or_else(|| err(node, "a CustomJoint needs a <SpatialTransform>"))?;
    let axis_node =
        |name: &str| elements(st).find(|a| a.tag_name().name() == "TransformAxis" && a.attribute("name") == Some(name));
    let joint = format!("of {} '{}'", node.tag_name().name(), node.attribute("name").unwrap_or_default());
    let ax_err = |a: Node, reason: String| within(err(a, reason), &joint);
    let mut used: Vec<Option<String>> = vec![None; coords.len()];
    let mut steps = Vec::new();
    for (prismatic, names) in
        [(true, ["translation1", "translation2", "translation3"]), (false, ["rotation1", "rotation2", "rotation3"])]
    {
        let mut group_axes: Vec<(Vec3, String)> = Vec::new();
        for axis_name in names {
            let Some(a) = axis_node(axis_name) else { continue };
            let axis = prop_vec3(a, "axis", [0.0; 3]).map_err(|e| within(e, &joint))?;
            let cnames: Vec<String> =
                prop_text(a, "coordinates").unwrap_or_default().split_whitespace().map(str::to_string).collect();
            let func = function_element(a)
                .map(read_function)
                .transpose()
                .map_err(|e| within(e, &format!("in TransformAxis '{axis_name}' {joint}")))?;
            let func = match (func, cnames.len()) {
                (Some(f), _) => f,
                (None, 1) => Func::Linear { slope: 1.0, intercept: 0.0 },
                (None, _) => Func::Constant(0.0),
            };
            if cnames.len() > 1 {
                return Err(ax_err(
                    a,
                    format!("driven by {} coordinates {cnames:?} (a coupler): not supported", cnames.len()),
                ));
            }
            let trivial = match func {
                Func::Constant(v) if cnames.is_empty() => v == 0.0,
                Func::Constant(_) => {
                    return Err(ax_err(
                        a,
                        format!("coordinate '{}' with a Constant function moves nothing (not supported)", cnames[0]),
                    ));
                }
                Func::Linear { .. } if cnames.is_empty() => {
                    return Err(ax_err(a, "a LinearFunction needs a coordinate".into()));
                }
                Func::Linear { .. } => false,
            };
            if trivial {
                continue;
            }
            if !(axis.norm() > 1e-12) {
                return Err(ax_err(a, format!("<axis>: zero axis {:?}", axis.as_slice())));
            }
            let axis = axis.normalize();
            for (other, other_name) in &group_axes {
                if axis.cross(other).norm() < 1e-5 {
                    return Err(ax_err(a, format!("<axis> is collinear with the axis of '{other_name}'")));
                }
            }
            group_axes.push((axis, axis_name.to_string()));
            match func {
                Func::Constant(v) => {
                    steps.push(Step::Fixed(motion(prismatic, &axis, v)));
                }
                Func::Linear { slope, intercept } => {
                    let cname = &cnames[0];
                    if (slope.abs() - 1.0).abs() > 1e-12 {
                        return Err(ax_err(
                            a,
                            format!(
                                "LinearFunction slope {slope} on coordinate '{cname}': only slopes ±1 are supported \
                                 (a scaled coordinate is a coupler)"
                            ),
                        ));
                    }
                    let ci = match coords.iter().position(|c| &c.name == cname) {
                        Some(i) => i,
                        None => {
                            // OpenSim creates a coordinate the SpatialTransform names but <coordinates> lacks.
                            coords.push(CoordDef {
                                name: cname.clone(),
                                default_value: 0.0,
                                range: [-10.0, 10.0],
                                fixed: None,
                            });
                            used.push(None);
                            coords.len() - 1
                        }
                    };
                    if let Some(prev) = &used[ci] {
                        return Err(ax_err(
                            a,
                            format!(
                                "coordinate '{cname}' already drives '{prev}' (a coupled coordinate): not supported"
                            ),
                        ));
                    }
                    used[ci] = Some(axis_name.to_string());
                    steps.push(Step::Coord { coord: ci, prismatic, axis, slope: slope.signum(), intercept });
                }
            }
        }
    }
    if let Some(i) = used.iter().position(Option::is_none) {
        return Err(err(node, format!("coordinate '{}' drives no TransformAxis", coords[i].name)));
    }
    Ok(steps)
}

/// Rotation about (or translation along) a unit axis by `v`.
fn motion(prismatic: bool, axis: &Vec3, v: f64) -> Se3 {
    if prismatic { JointModel::prismatic(*axis).transform(v) } else { JointModel::revolute(*axis).transform(v) }
}

// ---------------------------------------------------------------------------------------------------------
// Building the model
// ---------------------------------------------------------------------------------------------------------

/// A step after the coordinates' fixed values are known.
enum Resolved {
    Fixed(Se3),
    Joint { name: String, model: JointModel, params: JointParams },
}

/// Appends a fixed transform, merging it into a fixed transform just before.
fn push_fixed(r: &mut Vec<Resolved>, x: Se3) {
    match r.last_mut() {
        Some(Resolved::Fixed(prev)) => *prev = prev.compose(&x),
        _ => r.push(Resolved::Fixed(x)),
    }
}

/// A joint's parent and child frames, resolved to the ground or bodies they are fixed to.
struct Link {
    parent: Base,
    x_parent_f: Se3,
    child: usize,
    x_child_m: Se3,
    /// The child frame when it is an offset frame (it may become the joint's body frame).
    child_offset: Option<usize>,
}

/// The model as it is assembled, and what the steps share.
struct Assembly {
    builder: ModelBuilder,
    /// Frame names taken (ground, bodies, then each frame added).
    used_names: HashSet<String>,
    warnings: Vec<String>,
    /// (model joint, placement in it) of each body.
    body_place: Vec<Option<(JointIndex, Se3)>>,
    /// Offset frames that became a joint's body frame.
    offset_frame_name: HashMap<usize, String>,
    coordinates_fixed: HashMap<String, Option<f64>>,
}

impl Assembly {
    fn new(r: &Reader) -> Self {
        let mut used_names: HashSet<String> = HashSet::new();
        used_names.insert(r.ground_name.clone());
        // Names that stay as they are: bodies (unique in OpenSim).
        for b in &r.bodies {
            used_names.insert(b.name.clone());
        }
        Assembly {
            builder: ModelBuilder::new(&r.model_name, &r.ground_name),
            used_names,
            warnings: Vec::new(),
            body_place: vec![None; r.bodies.len()],
            offset_frame_name: HashMap::new(),
            coordinates_fixed: HashMap::new(),
        }
    }

    /// (model joint, placement in it) of placement `x` in `base`.
    fn place_of(&self, base: Base, x: &Se3) -> (JointIndex, Se3) {
        match base {
            Base::Ground => (0, *x),
            Base::Body(b) => {
                let (j, xb) = self.body_place[b].unwrap_or((0, Se3::IDENTITY));
                (j, xb.compose(x))
            }
        }
    }
}

/// A coordinate's value when it is locked by the caller or in the file.
fn fixed_value(locked: &[(String, f64)], c: &CoordDef) -> Option<f64> {
    locked.iter().find(|(n, _)| *n == c.name).map(|(_, q)| *q).or(c.fixed)
}

impl Reader {
    fn resolve(&self, from: &str, socket: &str, element: &str) -> Result<FrameRef, ModelError> {
        let abs = normalize(from, socket);
        if let Some(f) = self.frames.get(&abs) {
            return Ok(*f);
        }
        if !socket.starts_with('/')
            && let Some(f) = self.frames.get(&normalize("", socket))
        {
            return Ok(*f);
        }
        let last = abs.rsplit('/').next().unwrap_or_default();
        let leaf = |k: &String| k.rsplit('/').next().unwrap_or_default().to_string();
        let leaves: std::collections::BTreeSet<String> = self.frames.keys().map(leaf).collect();
        let close: HashSet<String> = close_names(last, leaves.iter().map(String::as_str)).into_iter().collect();
        let mut candidates: Vec<String> = self.frames.keys().filter(|k| close.contains(&leaf(k))).cloned().collect();
        candidates.sort();
        candidates.truncate(5);
        let hint =
            if candidates.is_empty() { String::new() } else { format!(" (did you mean: {}?)", candidates.join(", ")) };
        let resolved = if abs == socket { String::new() } else { format!(" (resolved to '{abs}')") };
        Err(ModelError::Osim {
            element: element.to_string(),
            reason: format!("unknown frame '{socket}'{resolved}: no body, ground or offset frame there{hint}"),
        })
    }

    /// The ground or body a frame is fixed to, and the frame's placement in it.
    fn base_of(&self, f: FrameRef) -> Result<(Base, Se3), ModelError> {
        let mut f = f;
        let mut x = Se3::IDENTITY;
        for _ in 0..=self.offsets.len() {
            match f {
                FrameRef::Ground => return Ok((Base::Ground, x)),
                FrameRef::Body(b) => return Ok((Base::Body(b), x)),
                FrameRef::Offset(i) => {
                    let o = &self.offsets[i];
                    x = o.placement.compose(&x);
                    f = self.resolve(&o.path, &o.parent_socket, &o.element)?;
                }
            }
        }
        let FrameRef::Offset(i) = f else { unreachable!("the loop returns for ground and bodies") };
        Err(ModelError::Osim {
            element: self.offsets[i].element.clone(),
            reason: "offset frames form a loop (a frame is its own parent)".into(),
        })
    }

    fn build(self, locked: &[(String, f64)]) -> Result<OsimModel, ModelError> {
        self.check_locks(locked)?;
        let (links, children) = self.links()?;
        let mut out = Assembly::new(&self);
        self.place_bodies(&links, &children, locked, &mut out)?;
        self.add_inertias(&mut out)?;
        let frame_of_offset = self.add_offset_frames(&mut out)?;
        let markers = self.add_markers(&mut out)?;
        let frame_name = |f: FrameRef| -> String {
            match f {
                FrameRef::Ground => self.ground_name.clone(),
                FrameRef::Body(b) => self.bodies[b].name.clone(),
                FrameRef::Offset(o) => frame_of_offset.get(&o).cloned().unwrap_or_default(),
            }
        };

        // IMUs.
        let mut imus = Vec::new();
        for imu in &self.imus {
            let f = self.resolve(&imu.path, &imu.frame_socket, &imu.element)?;
            imus.push(OsimImu { name: imu.name.clone(), frame: frame_name(f) });
        }

        let Assembly { builder, mut warnings, coordinates_fixed, .. } = out;
        let model = self.finish_model(builder, &mut warnings)?;
        let coordinates = self
            .joints
            .iter()
            .flat_map(|j| {
                j.coords.iter().map(|c| OsimCoordinate {
                    name: c.name.clone(),
                    joint: j.name.clone(),
                    default_value: c.default_value,
                    range: c.range,
                    fixed: coordinates_fixed.get(&c.name).copied().flatten(),
                })
            })
            .collect();
        Ok(OsimModel { model, coordinates, imus, markers })
    }

    /// Checks the caller's locks: each names a coordinate and has a finite value.
    fn check_locks(&self, locked: &[(String, f64)]) -> Result<(), ModelError> {
        let all_coords: Vec<&str> = self.joints.iter().flat_map(|j| j.coords.iter().map(|c| c.name.as_str())).collect();
        for (name, q) in locked {
            if !all_coords.contains(&name.as_str()) {
                return Err(ModelError::UnknownJoint {
                    name: name.clone(),
                    candidates: close_names(name, all_coords.iter().copied()),
                });
            }
            if !q.is_finite() {
                return Err(ModelError::NonFinite { element: format!("locked coordinate '{name}'"), field: "value" });
            }
        }
        Ok(())
    }

    /// Joint frames → bases; the tree: a link per joint, and the joints under ground (`[0]`) and under each
    /// body `b` (`[b + 1]`). An error for a joint whose child is ground or its parent's body, a body with two
    /// parent joints, or a body with none.
    fn links(&self) -> Result<(Vec<Link>, Vec<Vec<usize>>), ModelError> {
        let nb = self.bodies.len();
        let mut links = Vec::with_capacity(self.joints.len());
        let mut parent_joint: Vec<Option<usize>> = vec![None; nb];
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); nb + 1]; // [0] = ground, [b + 1] = body b
        for (ji, j) in self.joints.iter().enumerate() {
            let pf = self.resolve(&j.path, &j.parent_socket, &j.element)?;
            let cf = self.resolve(&j.path, &j.child_socket, &j.element)?;
            let (parent, x_parent_f) = self.base_of(pf)?;
            let (child, x_child_m) = self.base_of(cf)?;
            let child = match child {
                Base::Body(b) => b,
                Base::Ground => {
                    return Err(ModelError::Osim {
                        element: j.element.clone(),
                        reason: format!(
                            "its child frame '{}' is on ground (reversed joints are not supported)",
                            j.child_socket
                        ),
                    });
                }
            };
            if parent == Base::Body(child) {
                return Err(ModelError::Osim {
                    element: j.element.clone(),
                    reason: format!("parent and child frames are both on body '{}'", self.bodies[child].name),
                });
            }
            if let Some(prev) = parent_joint[child] {
                return Err(ModelError::Osim {
                    element: j.element.clone(),
                    reason: format!(
                        "body '{}' is already the child of joint '{}' (kinematic loops are not supported)",
                        self.bodies[child].name, self.joints[prev].name
                    ),
                });
            }
            parent_joint[child] = Some(ji);
            children[match parent {
                Base::Ground => 0,
                Base::Body(b) => b + 1,
            }]
            .push(ji);
            let child_offset = match cf {
                FrameRef::Offset(i) => Some(i),
                _ => None,
            };
            links.push(Link { parent, x_parent_f, child, x_child_m, child_offset });
        }
        if let Some(b) = (0..nb).find(|&b| parent_joint[b].is_none()) {
            return Err(ModelError::Osim {
                element: self.bodies[b].element.clone(),
                reason: "no joint connects this body to its parent (add a joint, e.g. a FreeJoint to ground)".into(),
            });
        }
        Ok((links, children))
    }

    /// Adds the joints from ground down the tree (depth first, in file order), placing each body; an error
    /// for a body not connected to ground.
    fn place_bodies(
        &self,
        links: &[Link],
        children: &[Vec<usize>],
        locked: &[(String, f64)],
        out: &mut Assembly,
    ) -> Result<(), ModelError> {
        let mut stack: Vec<usize> = children[0].iter().rev().copied().collect();
        while let Some(ji) = stack.pop() {
            let l = &links[ji];
            self.place_joint(ji, l, locked, out)?;
            stack.extend(children[l.child + 1].iter().rev().copied());
        }
        if let Some(b) = (0..self.bodies.len()).find(|&b| out.body_place[b].is_none()) {
            return Err(ModelError::Osim {
                element: self.bodies[b].element.clone(),
                reason: "this body is not connected to ground (its joints form a loop)".into(),
            });
        }
        Ok(())
    }

    /// Adds joint `ji` (its movable coordinates as model joints, the rest as fixed transforms) below its
    /// parent body, and places its child body.
    fn place_joint(&self, ji: usize, l: &Link, locked: &[(String, f64)], out: &mut Assembly) -> Result<(), ModelError> {
        let j = &self.joints[ji];
        let (pj, x_pj_parent) = match l.parent {
            Base::Ground => (0, Se3::IDENTITY),
            Base::Body(b) => out.body_place[b].ok_or_else(|| ModelError::Osim {
                element: j.element.clone(),
                reason: format!("parent body '{}' is not connected to ground", self.bodies[b].name),
            })?,
        };
        // Resolve the coordinates' values into fixed transforms and movable joints.
        let mut resolved: Vec<Resolved> = Vec::new();
        for c in &j.coords {
            out.coordinates_fixed.insert(c.name.clone(), fixed_value(locked, c));
        }
        for s in &j.steps {
            match s {
                Step::Fixed(x) => push_fixed(&mut resolved, *x),
                Step::Coord { coord, prismatic, axis, slope, intercept } => {
                    let c = &j.coords[*coord];
                    if let Some(q) = fixed_value(locked, c) {
                        push_fixed(&mut resolved, motion(*prismatic, axis, slope * q + intercept));
                        continue;
                    }
                    if *intercept != 0.0 {
                        push_fixed(&mut resolved, motion(*prismatic, axis, *intercept));
                    }
                    let a = snap_axis(axis * *slope);
                    let model = if *prismatic { JointModel::prismatic(a) } else { JointModel::revolute(a) };
                    let params = JointParams { lower: c.range[0], upper: c.range[1], ..JointParams::default() };
                    resolved.push(Resolved::Joint { name: c.name.clone(), model, params });
                }
            }
        }
        let placed = self.add_chain(j, l, resolved, pj, x_pj_parent.compose(&l.x_parent_f), out);
        out.body_place[l.child] = Some(placed);
        Ok(())
    }

    /// Adds the resolved steps of joint `j` after model joint `cur` and the placement `pending` in it, and
    /// returns where the child body is: (model joint, placement in it).
    fn add_chain(
        &self,
        j: &JointDef,
        l: &Link,
        resolved: Vec<Resolved>,
        cur: JointIndex,
        pending: Se3,
        out: &mut Assembly,
    ) -> (JointIndex, Se3) {
        let n_movable = resolved.iter().filter(|r| matches!(r, Resolved::Joint { .. })).count();
        let ends_with_joint = matches!(resolved.last(), Some(Resolved::Joint { .. }));
        let body = &self.bodies[l.child];
        let x_m_b = l.x_child_m.inverse();
        let (mut cur, mut pending) = (cur, pending);
        let mut k = 0usize;
        let mut placed: Option<(JointIndex, Se3)> = None;
        let builder = &mut out.builder;
        for r in resolved {
            match r {
                Resolved::Fixed(x) => pending = pending.compose(&x),
                Resolved::Joint { name, model, params } => {
                    k += 1;
                    let last = k == n_movable && ends_with_joint;
                    if !last {
                        let dummy = unique_name(&mut out.used_names, format!("{}_dummy{k}", j.name), &mut out.warnings);
                        cur = builder.add_joint(cur, &name, model, pending, params, &dummy);
                        pending = Se3::IDENTITY;
                    } else if l.x_child_m.translation == Vec3::zeros() {
                        // The joint frame takes the body's axes: it is the body frame.
                        let r_mb = x_m_b.rotation;
                        let model = match model {
                            JointModel::Revolute { axis, .. } => {
                                JointModel::revolute(snap_axis(r_mb.transpose() * axis))
                            }
                            JointModel::Prismatic { axis } => JointModel::prismatic(snap_axis(r_mb.transpose() * axis)),
                            JointModel::Universe => model,
                        };
                        let placement = pending.compose(&Se3::new(r_mb, Vec3::zeros()));
                        cur = builder.add_joint(cur, &name, model, placement, params, &body.name);
                        placed = Some((cur, Se3::IDENTITY));
                    } else {
                        // The joint frame is the child offset frame; the body is a fixed frame on it.
                        let fname = match l.child_offset {
                            Some(oi) => {
                                let n = unique_name(&mut out.used_names, self.offset_name(oi), &mut out.warnings);
                                out.offset_frame_name.insert(oi, n.clone());
                                n
                            }
                            None => unique_name(&mut out.used_names, format!("{}_child", j.name), &mut out.warnings),
                        };
                        cur = builder.add_joint(cur, &name, model, pending, params, &fname);
                        builder.add_frame(&body.name, cur, x_m_b);
                        placed = Some((cur, x_m_b));
                    }
                }
            }
        }
        match placed {
            Some(p) => p,
            None => {
                let x = pending.compose(&x_m_b);
                builder.add_frame(&body.name, cur, x);
                (cur, x)
            }
        }
    }

    /// Adds each body's inertia (checked) where the body is placed.
    fn add_inertias(&self, out: &mut Assembly) -> Result<(), ModelError> {
        for (bi, b) in self.bodies.iter().enumerate() {
            check_inertia(b, &mut out.warnings)?;
            let (j, x) = out.place_of(Base::Body(bi), &Se3::IDENTITY);
            let local = Inertia::from_com(b.mass, Vec3::zeros(), b.inertia_com);
            let y = Se3::new(Mat3::identity(), b.com).act_inertia(&local);
            out.builder.add_inertia(j, &x, &y);
        }
        Ok(())
    }

    /// Adds the offset frames that are not a joint's body frame (every one is a named frame); returns the
    /// frame name of every offset frame.
    fn add_offset_frames(&self, out: &mut Assembly) -> Result<HashMap<usize, String>, ModelError> {
        let mut frame_of_offset: HashMap<usize, String> = out.offset_frame_name.clone();
        for (oi, _) in self.offsets.iter().enumerate() {
            if out.offset_frame_name.contains_key(&oi) {
                continue;
            }
            let (base, x) = self.base_of(FrameRef::Offset(oi))?;
            let (j, xj) = out.place_of(base, &x);
            let name = unique_name(&mut out.used_names, self.offset_name(oi), &mut out.warnings);
            out.builder.add_frame(&name, j, xj);
            frame_of_offset.insert(oi, name);
        }
        Ok(frame_of_offset)
    }

    /// Adds a frame per marker (one for markers listed again with the same name and placement); returns
    /// their names.
    fn add_markers(&self, out: &mut Assembly) -> Result<Vec<String>, ModelError> {
        let mut markers: Vec<String> = Vec::new();
        let mut marker_place: HashMap<String, (JointIndex, Se3)> = HashMap::new();
        let mut merged = 0usize;
        for m in &self.markers {
            let f = self.resolve(&m.path, &m.parent_socket, &m.element)?;
            let (base, x) = self.base_of(f)?;
            let (j, xj) = out.place_of(base, &x.compose(&Se3::new(Mat3::identity(), m.location)));
            if let Some(prev) = marker_place.get(&m.name)
                && prev.0 == j
                && prev.1 == xj
            {
                merged += 1;
                continue;
            }
            let name = unique_name(&mut out.used_names, m.name.clone(), &mut out.warnings);
            marker_place.entry(name.clone()).or_insert((j, xj));
            out.builder.add_frame(&name, j, xj);
            markers.push(name);
        }
        if merged > 0 {
            out.warnings.push(format!(
                "OpenSim model: {merged} marker(s) listed again with the same name and placement (e.g. in \
                 <components> and a MarkerSet) were merged"
            ));
        }
        Ok(markers)
    }

    /// Builds the model with the file's gravity and the warnings (with one about what was ignored); an error
    /// for a movable joint whose whole subtree is massless (it makes M singular).
    fn finish_model(&self, builder: ModelBuilder, warnings: &mut Vec<String>) -> Result<Model, ModelError> {
        let mut model = builder.build();
        model.gravity = self.gravity.unwrap_or(Vec3::new(
            OPENSIM_DEFAULT_GRAVITY[0],
            OPENSIM_DEFAULT_GRAVITY[1],
            OPENSIM_DEFAULT_GRAVITY[2],
        ));
        check_no_massless_subtree(&model)?;
        if !self.ignored.is_empty() {
            let parts: Vec<String> = self
                .ignored
                .iter()
                .map(|(cat, kinds)| {
                    let n: usize = kinds.values().sum();
                    let list: Vec<String> = kinds.iter().map(|(k, c)| format!("{c} {k}")).collect();
                    format!("{n} {cat} ({})", list.join(", "))
                })
                .collect();
            warnings
                .push(format!("OpenSim model: ignored what the rigid-body model does not use: {}", parts.join("; ")));
        }
        model.warnings = std::mem::take(warnings);
        Ok(model)
    }

    /// Frame name of an offset frame: its own name, or `<joint>/<name>` inside a joint.
    fn offset_name(&self, oi: usize) -> String {
        let o = &self.offsets[oi];
        match &o.joint {
            Some(j) => format!("{j}/{}", o.name),
            None => o.name.clone(),
        }
    }
}

/// `name`, or (when taken) `name#2`, `name#3`, … with a warning.
fn unique_name(used: &mut HashSet<String>, name: String, warnings: &mut Vec<String>) -> String {
    if used.insert(name.clone()) {
        return name;
    }
    let mut k = 2;
    loop {
        let n = format!("{name}#{k}");
        if used.insert(n.clone()) {
            warnings.push(format!("OpenSim model: a second frame named '{name}' is called '{n}'"));
            return n;
        }
        k += 1;
    }
}

fn check_inertia(b: &BodyDef, warnings: &mut Vec<String>) -> Result<(), ModelError> {
    let eig = SymmetricEigen::new(b.inertia_com).eigenvalues;
    let scale = eig.iter().fold(0.0_f64, |a, v| a.max(v.abs())).max(1e-300);
    let tol = 1e-9 * scale;
    if eig.iter().any(|&l| l < -tol) {
        return Err(ModelError::Osim {
            element: b.element.clone(),
            reason: format!("inertia tensor not positive semi-definite (principal moments {:?})", eig.as_slice()),
        });
    }
    let (x, y, z) = (eig[0], eig[1], eig[2]);
    if x + y < z - tol || x + z < y - tol || y + z < x - tol {
        warnings.push(format!(
            "body '{}': principal moments of inertia {:?} violate the triangle inequality",
            b.name,
            eig.as_slice()
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_resolve_like_opensim() {
        assert_eq!(normalize("/bodyset/pelvis/pelvis_imu", ".."), "/bodyset/pelvis");
        assert_eq!(normalize("/jointset/hip_r", "pelvis_offset"), "/jointset/hip_r/pelvis_offset");
        assert_eq!(normalize("/markerset/RASI", "/bodyset/pelvis"), "/bodyset/pelvis");
        assert_eq!(normalize("/a/b", "../../ground"), "/ground");
    }

    #[test]
    fn body_fixed_xyz_is_rx_ry_rz() {
        let r = body_fixed_xyz(&Vec3::new(0.3, -0.2, 0.1));
        let e = nalgebra::Rotation3::from_axis_angle(&Vec3::x_axis(), 0.3)
            * nalgebra::Rotation3::from_axis_angle(&Vec3::y_axis(), -0.2)
            * nalgebra::Rotation3::from_axis_angle(&Vec3::z_axis(), 0.1);
        assert!((r - e.matrix()).amax() < 1e-15);
    }

    #[test]
    fn open_elements_finds_the_innermost() {
        let open = open_elements("<a>\n<!-- <x> -->\n<b name=\"n\" k='>'>\n<c/>\n<d></d>");
        assert_eq!(open.len(), 2);
        assert_eq!(open[1], ("b".to_string(), Some("n".to_string()), 3));
    }
}
