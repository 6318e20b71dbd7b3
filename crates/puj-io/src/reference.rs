//! What the loop steers to: a [`Reference`] gives the target and its velocity at a time since
//! the start of the run. A fixed [`Target`] and a [`Trajectory`] (from CSV) are built in.

use nalgebra::{Translation3, UnitQuaternion, Vector3, Vector6};
use puj_core::Pose;
use puj_core::control::Target;

use crate::error::{Error, Result};

/// A target that may move: `at(t)` gives the target (base-independent world frame, the frame
/// of the measurements) and its velocity `[v; ω]` (m/s, rad/s) at `t` seconds into the run.
pub trait Reference {
    fn at(&mut self, t_s: f64) -> Result<(Target, Option<Vector6<f64>>)>;
}

impl Reference for Target {
    fn at(&mut self, _t_s: f64) -> Result<(Target, Option<Vector6<f64>>)> {
        Ok((*self, None))
    }
}

/// A piecewise-linear trajectory of tip positions (and optionally orientations), sampled at
/// increasing times. Between samples the position is interpolated linearly and the orientation
/// by slerp; the velocity is that of the segment. Before the first sample the first is held,
/// after the last the last (velocity zero).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Sample times (s), strictly increasing.
    pub t_s: Vec<f64>,
    /// Positions (m).
    pub position_m: Vec<Vector3<f64>>,
    /// Orientations, when the trajectory is of poses.
    pub orientation: Option<Vec<UnitQuaternion<f64>>>,
}

impl Trajectory {
    /// Parses CSV text with a header line: columns `t,x,y,z` (s, m) and optionally
    /// `qx,qy,qz,qw` (a unit quaternion; it is normalised). Blank lines and lines starting with
    /// `#` are skipped. Errors name the line and column.
    pub fn from_csv(text: &str) -> Result<Self> {
        let bad = |line: usize, message: String| Error::Input {
            argument: "trajectory".to_owned(),
            message: format!("line {line}: {message}"),
        };
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let (hl, header) = lines.next().ok_or_else(|| {
            bad(
                1,
                "empty file; expected a header t,x,y,z[,qx,qy,qz,qw]".into(),
            )
        })?;
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let pose = match names.as_slice() {
            ["t", "x", "y", "z"] => false,
            ["t", "x", "y", "z", "qx", "qy", "qz", "qw"] => true,
            _ => {
                return Err(bad(
                    hl,
                    format!("header {header:?}; expected t,x,y,z or t,x,y,z,qx,qy,qz,qw"),
                ));
            }
        };
        let mut t_s = Vec::new();
        let mut position_m = Vec::new();
        let mut orientation = Vec::new();
        for (ln, l) in lines {
            let v: Vec<f64> = l
                .split(',')
                .enumerate()
                .map(|(c, s)| {
                    let x: f64 = s.trim().parse().map_err(|_| {
                        bad(
                            ln,
                            format!("column {} ({:?}) is not a number", c + 1, s.trim()),
                        )
                    })?;
                    if x.is_finite() {
                        Ok(x)
                    } else {
                        Err(bad(ln, format!("column {} is not finite ({x})", c + 1)))
                    }
                })
                .collect::<Result<_>>()?;
            if v.len() != names.len() {
                return Err(bad(
                    ln,
                    format!("{} values; the header has {}", v.len(), names.len()),
                ));
            }
            if let Some(&last) = t_s.last() {
                if v[0] <= last {
                    return Err(bad(
                        ln,
                        format!("t = {} must exceed the previous t = {last}", v[0]),
                    ));
                }
            }
            t_s.push(v[0]);
            position_m.push(Vector3::new(v[1], v[2], v[3]));
            if pose {
                let q = nalgebra::Quaternion::new(v[7], v[4], v[5], v[6]);
                if q.norm() < 1e-9 {
                    return Err(bad(ln, "quaternion of zero length".into()));
                }
                orientation.push(UnitQuaternion::from_quaternion(q));
            }
        }
        if t_s.is_empty() {
            return Err(bad(hl, "no samples after the header".into()));
        }
        Ok(Self {
            t_s,
            position_m,
            orientation: pose.then_some(orientation),
        })
    }

    /// Duration from the first to the last sample (s).
    pub fn duration_s(&self) -> f64 {
        self.t_s.last().copied().unwrap_or(0.0) - self.t_s.first().copied().unwrap_or(0.0)
    }
}

impl Reference for Trajectory {
    fn at(&mut self, t_s: f64) -> Result<(Target, Option<Vector6<f64>>)> {
        let n = self.t_s.len();
        let k = self.t_s.partition_point(|&s| s <= t_s);
        let (i, j, u) = if k == 0 {
            (0, 0, 0.0)
        } else if k >= n {
            (n - 1, n - 1, 0.0)
        } else {
            let (a, b) = (self.t_s[k - 1], self.t_s[k]);
            (k - 1, k, (t_s - a) / (b - a))
        };
        let span = if i == j {
            f64::INFINITY
        } else {
            self.t_s[j] - self.t_s[i]
        };
        let (pi, pj) = (self.position_m[i], self.position_m[j]);
        let p = pi + (pj - pi) * u;
        let v = (pj - pi) / span;
        let (target, w) = match &self.orientation {
            None => (Target::Position(p), Vector3::zeros()),
            Some(q) => {
                let r = q[i].slerp(&q[j], u);
                let w = (q[j] * q[i].inverse()).scaled_axis() / span;
                (
                    Target::Pose(Pose::from_parts(
                        Translation3::from(p),
                        r.to_rotation_matrix(),
                    )),
                    w,
                )
            }
        };
        Ok((target, Some(Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn position_trajectory_interpolates_and_holds_its_ends() {
        let mut t = Trajectory::from_csv("t,x,y,z\n0,0,0,0.5\n2,0.2,0,0.5\n# done\n").unwrap();
        let (Target::Position(p), Some(v)) = t.at(0.5).unwrap() else {
            panic!("a position target with a velocity")
        };
        assert!((p - Vector3::new(0.05, 0.0, 0.5)).norm() < 1e-15);
        assert!((v[0] - 0.1).abs() < 1e-15 && v[1] == 0.0);
        let (Target::Position(p), Some(v)) = t.at(5.0).unwrap() else {
            panic!()
        };
        assert_eq!((p.x, v.norm()), (0.2, 0.0));
        let (Target::Position(p), _) = t.at(-1.0).unwrap() else {
            panic!()
        };
        assert_eq!(p.x, 0.0);
    }

    #[test]
    fn pose_trajectory_slerps_with_the_angular_velocity_of_the_segment() {
        let s = (0.25f64).sin();
        let c = (0.25f64).cos();
        let text = format!("t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n1,0,0,0,0,0,{s},{c}\n");
        let mut t = Trajectory::from_csv(&text).unwrap();
        let (Target::Pose(p), Some(v)) = t.at(0.5).unwrap() else {
            panic!("a pose target")
        };
        let angle = p.rotation.scaled_axis();
        assert!((angle.z - 0.25).abs() < 1e-12, "{angle:?}");
        assert!((v[5] - 0.5).abs() < 1e-12, "{v:?}");
    }

    #[test]
    fn bad_csv_names_line_and_column() {
        let e = Trajectory::from_csv("t,x,y\n").unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("header"), "{e}");
        let e = Trajectory::from_csv("t,x,y,z\n0,0,0,0\n1,0,abc,0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3") && e.contains("column 3"), "{e}");
        let e = Trajectory::from_csv("t,x,y,z\n0,0,0,0\n0,0,0,0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3") && e.contains("must exceed"), "{e}");
        let e = Trajectory::from_csv("t,x,y,z\n0,0,nan,0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not finite"), "{e}");
    }
}
