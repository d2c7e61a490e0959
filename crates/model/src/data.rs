//! [`Data`]: every buffer the algorithms write, allocated once from a [`Model`].

use nalgebra::{DMatrix, DVector, Matrix6xX};

use crate::model::Model;
use crate::spatial::{ArticulatedInertia, Force, Inertia, Motion, Se3};

/// Per-model scratch and results (Pinocchio's `Data`). Create once with [`Data::new`]; the algorithms
/// overwrite the fields they document and allocate nothing.
#[derive(Clone, Debug)]
pub struct Data {
    /// Gravity the algorithms use, world frame, m/s². [`Data::new`] copies [`Model::gravity`]; a caller
    /// that estimates the gravity direction (a tilted base, `kinefuse_estimator`'s base-tilt states) sets
    /// it per evaluation instead of rebuilding the model. Changing `Model::gravity` later does not reach an
    /// existing `Data`.
    pub gravity: crate::spatial::Vec3,
    /// `parent_M_joint(q)`.
    pub li_m_i: Vec<Se3>,
    /// `world_M_joint(q)`.
    pub o_m_i: Vec<Se3>,
    /// Body spatial velocity in the body (joint) frame.
    pub v: Vec<Motion>,
    /// Body spatial acceleration in the body frame, **without** gravity (kinematic).
    pub a: Vec<Motion>,
    /// Body spatial acceleration in the body frame with the gravity offset (`a_0 = −g`).
    pub a_gf: Vec<Motion>,
    /// Body spatial force (RNEA).
    pub f: Vec<Force>,
    /// Joint torques (RNEA output), length nv.
    pub tau: DVector<f64>,
    /// Joint accelerations (ABA / forward-dynamics output), length nv.
    pub ddq: DVector<f64>,
    /// Nonlinear effects `C(q, q̇) q̇ + g(q)`, length nv.
    pub nle: DVector<f64>,
    /// Generalized gravity `g(q)`, length nv.
    pub g: DVector<f64>,
    /// Joint-space inertia matrix (CRBA output, full symmetric), nv×nv.
    pub mass_matrix: DMatrix<f64>,
    /// Cholesky factor of `mass_matrix` (lower), nv×nv.
    pub mass_chol: DMatrix<f64>,
    /// Frame Jacobian scratch/output, 6×nv, rows `[linear; angular]`.
    pub jacobian: Matrix6xX<f64>,
    /// `∂τ/∂q` (nv×nv, [`rnea_derivatives`](crate::rnea_derivatives)).
    pub dtau_dq: DMatrix<f64>,
    /// `∂τ/∂q̇` (nv×nv).
    pub dtau_dv: DMatrix<f64>,
    /// `∂q̈/∂q` (nv×nv, [`aba_derivatives`](crate::aba_derivatives)).
    pub ddq_dq: DMatrix<f64>,
    /// `∂q̈/∂q̇` (nv×nv).
    pub ddq_dv: DMatrix<f64>,
    /// `∂q̈/∂τ = M⁻¹` (nv×nv, full symmetric).
    pub minv: DMatrix<f64>,
    /// World-frame quantities of the last derivative pass.
    pub deriv: crate::derivatives::DerivativeData,
    pub(crate) ycrb: Vec<Inertia>,
    pub(crate) ia: Vec<ArticulatedInertia>,
    pub(crate) pa: Vec<Force>,
    pub(crate) u_col: Vec<Force>,
    pub(crate) inv_d: Vec<f64>,
    pub(crate) u: Vec<f64>,
    pub(crate) c: Vec<Motion>,
}

impl Data {
    /// Allocates every buffer for `model`.
    #[must_use]
    pub fn new(model: &Model) -> Self {
        let n = model.njoints();
        let nv = model.nv;
        Self {
            gravity: model.gravity,
            li_m_i: vec![Se3::IDENTITY; n],
            o_m_i: vec![Se3::IDENTITY; n],
            v: vec![Motion::ZERO; n],
            a: vec![Motion::ZERO; n],
            a_gf: vec![Motion::ZERO; n],
            f: vec![Force::ZERO; n],
            tau: DVector::zeros(nv),
            ddq: DVector::zeros(nv),
            nle: DVector::zeros(nv),
            g: DVector::zeros(nv),
            mass_matrix: DMatrix::zeros(nv, nv),
            mass_chol: DMatrix::zeros(nv, nv),
            jacobian: Matrix6xX::zeros(nv),
            dtau_dq: DMatrix::zeros(nv, nv),
            dtau_dv: DMatrix::zeros(nv, nv),
            ddq_dq: DMatrix::zeros(nv, nv),
            ddq_dv: DMatrix::zeros(nv, nv),
            minv: DMatrix::zeros(nv, nv),
            deriv: crate::derivatives::DerivativeData::new(n, nv),
            ycrb: vec![Inertia::ZERO; n],
            ia: vec![ArticulatedInertia::default(); n],
            pa: vec![Force::ZERO; n],
            u_col: vec![Force::ZERO; n],
            inv_d: vec![0.0; n],
            u: vec![0.0; n],
            c: vec![Motion::ZERO; n],
        }
    }
}
