//! # puj-core
//!
//! Kinematics, estimation and control of multi-segment soft robot arms with the Piecewise
//! Universal Joint (PUJ) model, plus the piecewise-constant-curvature (PCC) comparison model.
//!
//! * [`kinematics`]: the PUJ segment transform (both parametrizations), forward kinematics and
//!   analytic / finite-difference Jacobians of an immutable [`Arm`] with scratch [`ArmData`];
//! * [`estimation`]: measured frames → configuration, with diagnostics;
//! * [`pcc`]: the PCC arc, its fit, its PUJ equivalent and a PCC arm;
//! * [`pinv`]: the general pseudo-inverses (SVD Moore–Penrose, constant damping; allocating);
//! * [`dls`]: the fixed-size damped least-squares solve of the control tick (no allocation);
//! * [`actuation`]: the torque ⇄ chamber-pressure mapping (paper eqs. 6–7);
//! * [`control`]: the task-space controller (eq. 5) and its `[controller]` config;
//! * [`config`]: the one TOML schema.
//!
//! Units are SI (m, rad, N, Pa). Poses are [`Pose`] (rotation matrix + translation). No function
//! panics on bad input; the single-configuration paths do not allocate.
//!
//! ```
//! use puj_core::{Arm, Parametrization};
//! let arm = Arm::new(4, Parametrization::Paper).unwrap();
//! let mut data = arm.data();
//! let q = arm.rest_configuration();
//! arm.jacobian(&q, &mut data).unwrap();
//! assert!((data.frames[4].translation.z - 0.6).abs() < 1e-12);
//! ```

pub mod actuation;
pub mod config;
pub mod control;
pub mod dls;
pub mod error;
pub mod estimation;
pub mod kinematics;
pub mod pcc;
pub mod pinv;
pub mod so3;

pub use config::{Config, EstimationMethod, Parametrization};
pub use dls::DampedLeastSquares;
pub use error::{Error, Result};
pub use estimation::{Estimator, SegmentDiagnostics};
pub use kinematics::{Arm, ArmData, segment_transform, segment_transform_twist};
pub use pcc::PccArm;
pub use so3::Pose;

#[cfg(any(test, feature = "test-util"))]
pub mod testing;
