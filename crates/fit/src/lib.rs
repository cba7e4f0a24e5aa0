//! Centres and axes of rotation from marker trajectories.
//!
//! `handkin-fit` holds the estimators of Cerveri, Lopomo, Pedotti and
//! Ferrigno (2005), "Derivation of centers and axes of rotation for wrist and
//! fingers in a hand kinematic model", Ann. Biomed. Eng. 33:402–412, and the
//! methods they are compared with. It knows nothing of hands: it fits one
//! centre or one axis to markers that rotate about it.
//!
//! # Conventions
//! - Coordinates are millimetres; angles are radians inside, degrees only in
//!   fields whose name says so (`rom_deg`).
//! - Input is M marker trajectories over N frames ([`Trajectories`]); any
//!   sample may be missing (`None`). Zeros are never "missing". Frame indices
//!   are 0-based.
//! - The data must already be a pure rotation: markers of a distal segment
//!   expressed in the technical frame of the proximal one
//!   ([`track_segment`], [`express_in_segment`]).
//!
//! # Central types
//! - [`Trajectories`]: the input.
//! - [`fit_center`] with [`CenterOptions`] → [`CenterFit`]; methods in [`CenterMethod`].
//! - [`fit_axis`] with [`AxisOptions`] → [`AxisFit`]; methods in [`AxisMethod`].
//! - [`fit_two_axis`] with [`TwoAxisOptions`] → [`TwoAxisFit`]: the two axes of a 2-DoF joint
//!   from its segments' relative rotations.
//! - [`EsOptions`] and [`EsReport`]: the evolution strategy's settings and what it did.
//! - [`FitError`] with [`FitErrorKind`]: degenerate input, with the numbers.
//!
//! # Example
//! ```
//! use handkin_fit::{fit_center, CenterMethod, CenterOptions, Trajectories};
//! use nalgebra::{Point3, Rotation3, Vector3};
//!
//! // Two markers rotating about (10, 20, 30) in flexion and abduction.
//! let c = Vector3::new(10.0, 20.0, 30.0);
//! let local = [Vector3::new(0.0, 0.0, 25.0), Vector3::new(8.0, 0.0, 18.0)];
//! let mut samples = vec![Vec::new(), Vec::new()];
//! for j in 0..100 {
//!     let t = j as f64 / 100.0 * std::f64::consts::TAU;
//!     let r = Rotation3::from_euler_angles(0.6 * t.sin(), 0.2 * (2.0 * t).cos(), 0.0);
//!     for (s, p) in samples.iter_mut().zip(&local) {
//!         s.push(Some(Point3::from(c + r * p)));
//!     }
//! }
//! let t = Trajectories::unlabelled(samples).unwrap();
//! let fit = fit_center(&t, &CenterOptions::with_method(CenterMethod::Cfs)).unwrap();
//! assert!((fit.center.coords - c).norm() < 1e-9);
//! ```

#![deny(missing_docs)]

pub mod axis;
pub mod center;
pub mod chain;
mod data;
pub mod diag;
mod error;
pub mod es;
pub mod frame;
mod kernels;
pub mod two_axis;

pub use axis::{AxisFit, AxisMethod, AxisOptions, fit_axis};
pub use center::{
    CenterEstimate, CenterFit, CenterMethod, CenterOptions, estimate_center, fit_center,
};
pub use chain::{
    ChainFit, ChainJoint, ChainModel, ChainOptions, ChainPose, ChainPrior, ChainSegment, ChainStop,
    JointAngles, JointKind, chain_markers, chain_segment_poses, fit_chain, fit_chain_pose,
    fit_chain_with_priors,
};
pub use data::Trajectories;
pub use diag::MarkerRadius;
pub use error::{FitError, FitErrorKind};
pub use es::{DEFAULT_SEED, EsOptions, EsReport, EsStop};
pub use frame::{
    SegmentFrames, express_in_segment, fit_rigid, fit_shared_point, principal_frame, track_segment,
};
pub use two_axis::{TwoAxisFit, TwoAxisOptions, fit_two_axis};

/// The fewest present samples a marker needs to take part in a fit.
pub const MIN_FRAMES: usize = 10;
