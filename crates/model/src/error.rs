//! Errors of model construction and of algorithm calls.

use std::path::PathBuf;

/// Why a model could not be built or a call was refused. Every variant names the offending element.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// The URDF file could not be read or parsed.
    #[error("{path}: cannot read URDF: {message}")]
    UrdfParse {
        /// File (or `<string>`).
        path: PathBuf,
        /// Parser message.
        message: String,
    },
    /// A joint type kinefuse does not model.
    #[error("joint '{joint}': unsupported joint type '{kind}' (supported: revolute, continuous, prismatic, fixed)")]
    UnsupportedJoint {
        /// Joint name.
        joint: String,
        /// URDF type.
        kind: String,
    },
    /// A joint names a link that does not exist.
    #[error("joint '{joint}': {role} link '{link}' does not exist")]
    DanglingLink {
        /// Joint name.
        joint: String,
        /// `parent` or `child`.
        role: &'static str,
        /// The missing link.
        link: String,
    },
    /// A link is the child of two joints.
    #[error("link '{link}' is the child of two joints ('{first}' and '{second}')")]
    MultipleParents {
        /// Link name.
        link: String,
        /// First joint.
        first: String,
        /// Second joint.
        second: String,
    },
    /// Two links or two joints share a name.
    #[error("duplicate {kind} name '{name}'")]
    DuplicateName {
        /// `link` or `joint`.
        kind: &'static str,
        /// The name.
        name: String,
    },
    /// The kinematic graph has a loop.
    #[error("kinematic loop: link '{link}' is its own ancestor (joints must form a tree)")]
    Cycle {
        /// A link on the loop.
        link: String,
    },
    /// There is not exactly one root link.
    #[error("the model must have exactly one root link, found {found:?}")]
    Roots {
        /// The roots found.
        found: Vec<String>,
    },
    /// Physically impossible inertial parameters.
    #[error("link '{link}': non-physical inertia: {reason}")]
    NonPhysicalInertia {
        /// Link name.
        link: String,
        /// What is wrong.
        reason: String,
    },
    /// A movable joint drives no mass at all, so the mass matrix would be singular.
    #[error(
        "joint '{joint}': link '{link}' and everything below it have no <inertial> (zero mass and inertia); \
         the mass matrix would be singular"
    )]
    MissingInertial {
        /// Joint name.
        joint: String,
        /// Its child link.
        link: String,
    },
    /// A zero or non-finite joint axis.
    #[error("joint '{joint}': invalid axis {axis:?} (must be a finite non-zero vector)")]
    InvalidAxis {
        /// Joint name.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// A non-finite number in an origin, mass or inertia.
    #[error("{element}: non-finite value in {field}")]
    NonFinite {
        /// Element (link or joint name).
        element: String,
        /// Field.
        field: &'static str,
    },
    /// Mimic joints are not modelled.
    #[error("joint '{joint}': <mimic> joints are not supported")]
    Mimic {
        /// Joint name.
        joint: String,
    },
    /// A frame (link) name that the model does not have.
    #[error("unknown frame '{name}'{}", suggestion(.candidates))]
    UnknownFrame {
        /// The name asked for.
        name: String,
        /// Close names the model does have.
        candidates: Vec<String>,
    },
    /// A joint name that the model does not have (or that is fixed).
    #[error("unknown movable joint '{name}'{}", suggestion(.candidates))]
    UnknownJoint {
        /// The name asked for.
        name: String,
        /// Close names the model does have.
        candidates: Vec<String>,
    },
    /// An argument of the wrong length.
    #[error("{what}: expected length {expected}, got {found}")]
    SizeMismatch {
        /// Which argument.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        found: usize,
    },
    /// The OpenSim `.osim` file could not be read or is not well-formed XML.
    #[error("{path}: cannot read OpenSim model: {message}")]
    OsimParse {
        /// File (or `<string>`).
        path: PathBuf,
        /// What went wrong, with the line (and the element left open, for a truncated file).
        message: String,
    },
    /// An element of an OpenSim model outside the supported subset (see [`crate::load_osim`]), or
    /// inconsistent (a missing body, an unknown frame path, a bad number).
    #[error("OpenSim model: {element}: {reason}")]
    Osim {
        /// The element: its type, its name and its line, e.g. `CustomJoint 'knee_r' (line 951)`.
        element: String,
        /// What is wrong.
        reason: String,
    },
    /// The mass matrix was not positive definite (Cholesky pivot at `index`).
    #[error("mass matrix not positive definite (pivot {index})")]
    NotPositiveDefinite {
        /// Failing pivot.
        index: usize,
    },
}

fn suggestion(c: &[String]) -> String {
    if c.is_empty() { String::new() } else { format!(" (did you mean: {}?)", c.join(", ")) }
}

/// Names from `all` that look like `name` (shared prefix/suffix, or edit distance ≤ 2), at most 5.
pub(crate) fn close_names<'a>(name: &str, all: impl Iterator<Item = &'a str>) -> Vec<String> {
    let lower = name.to_ascii_lowercase();
    let mut out: Vec<(usize, String)> = all
        .filter_map(|n| {
            let l = n.to_ascii_lowercase();
            let d = edit_distance(&lower, &l);
            let related = l.contains(&lower) || lower.contains(&l);
            (d <= 2 || (related && !l.is_empty())).then(|| (d, n.to_string()))
        })
        .collect();
    out.sort();
    out.into_iter().take(5).map(|(_, n)| n).collect()
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != *cb)).min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// Checks a slice length at an algorithm's entry.
#[inline]
pub(crate) fn check_len(what: &'static str, s: &[f64], expected: usize) -> Result<(), ModelError> {
    if s.len() == expected { Ok(()) } else { Err(ModelError::SizeMismatch { what, expected, found: s.len() }) }
}
