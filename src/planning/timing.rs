//! Time parameterisation: each straight segment between waypoints gets the
//! fastest trapezoidal (or triangular) speed profile that keeps every joint
//! within its velocity and acceleration limits, starting and ending at rest,
//! and the trajectory is sampled at a fixed rate for streaming to the arm's
//! controller (a UR takes `servoj` targets at 500 Hz).

use mavlaunch_hal::models::kinematics::Joints;

/// A timed joint trajectory: samples every `dt_s` from t = 0 to the end
/// (the last sample is the final waypoint, at `duration_s`).
#[derive(Debug, Clone, PartialEq)]
pub struct TimedTrajectory {
    pub dt_s: f64,
    pub duration_s: f64,
    pub positions_rad: Vec<Joints>,
    pub velocities_rad_s: Vec<Joints>,
    pub waypoints: Vec<Joints>,
    pub waypoint_times_s: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TimingError {
    #[error("a trajectory needs at least one waypoint")]
    Empty,
    #[error("joint {joint}: velocity and acceleration limits must be positive and finite")]
    Limits { joint: usize },
    #[error("the sample rate must be positive and finite, got {0} Hz")]
    Rate(f64),
}

/// One segment's normalised profile s(t) in [0, 1].
#[derive(Debug, Clone, Copy)]
struct Profile {
    accel: f64,
    peak: f64,
    t_acc: f64,
    t_cruise: f64,
    duration: f64,
}

impl Profile {
    fn new(delta: &Joints, v_max: &Joints, a_max: &Joints) -> Self {
        let mut v = f64::INFINITY;
        let mut a = f64::INFINITY;
        for j in 0..6 {
            let d = delta[j].abs();
            if d > 0.0 {
                v = v.min(v_max[j] / d);
                a = a.min(a_max[j] / d);
            }
        }
        if !v.is_finite() {
            return Self {
                accel: 0.0,
                peak: 0.0,
                t_acc: 0.0,
                t_cruise: 0.0,
                duration: 0.0,
            };
        }
        if v * v / a >= 1.0 {
            // Triangular: the peak speed is never reached.
            let t_acc = (1.0 / a).sqrt();
            Self {
                accel: a,
                peak: a * t_acc,
                t_acc,
                t_cruise: 0.0,
                duration: 2.0 * t_acc,
            }
        } else {
            let t_acc = v / a;
            let t_cruise = (1.0 - v * t_acc) / v;
            Self {
                accel: a,
                peak: v,
                t_acc,
                t_cruise,
                duration: 2.0 * t_acc + t_cruise,
            }
        }
    }

    /// (s, ds/dt) at time t of the segment.
    fn at(&self, t: f64) -> (f64, f64) {
        if self.duration == 0.0 {
            return (1.0, 0.0);
        }
        let t = t.clamp(0.0, self.duration);
        let d_acc = 0.5 * self.accel * self.t_acc * self.t_acc;
        if t < self.t_acc {
            (0.5 * self.accel * t * t, self.accel * t)
        } else if t < self.t_acc + self.t_cruise {
            (d_acc + self.peak * (t - self.t_acc), self.peak)
        } else {
            let r = self.duration - t;
            ((1.0 - 0.5 * self.accel * r * r).min(1.0), self.accel * r)
        }
    }
}

/// Times `waypoints` within the limits and samples at `rate_hz`.
pub fn time_parameterize(
    waypoints: &[Joints],
    max_velocity_rad_s: &Joints,
    max_acceleration_rad_s2: &Joints,
    rate_hz: f64,
) -> Result<TimedTrajectory, TimingError> {
    if waypoints.is_empty() {
        return Err(TimingError::Empty);
    }
    for j in 0..6 {
        let ok = |x: f64| x.is_finite() && x > 0.0;
        if !(ok(max_velocity_rad_s[j]) && ok(max_acceleration_rad_s2[j])) {
            return Err(TimingError::Limits { joint: j });
        }
    }
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(TimingError::Rate(rate_hz));
    }
    let segments: Vec<(Joints, Joints, Profile)> = waypoints
        .windows(2)
        .map(|w| {
            let delta: Joints = std::array::from_fn(|j| w[1][j] - w[0][j]);
            (
                w[0],
                delta,
                Profile::new(&delta, max_velocity_rad_s, max_acceleration_rad_s2),
            )
        })
        .collect();
    let mut waypoint_times_s = vec![0.0];
    for (_, _, p) in &segments {
        let last = waypoint_times_s.last().copied().unwrap_or(0.0);
        waypoint_times_s.push(last + p.duration);
    }
    let duration_s = waypoint_times_s.last().copied().unwrap_or(0.0);
    let dt_s = 1.0 / rate_hz;
    let n = (duration_s / dt_s).ceil() as usize;
    let mut positions_rad = Vec::with_capacity(n + 1);
    let mut velocities_rad_s = Vec::with_capacity(n + 1);
    let mut seg = 0usize;
    for k in 0..=n {
        let t = (k as f64 * dt_s).min(duration_s);
        while seg + 1 < segments.len() && t > waypoint_times_s[seg + 1] {
            seg += 1;
        }
        match segments.get(seg) {
            Some((q0, delta, profile)) => {
                let (s, ds) = profile.at(t - waypoint_times_s[seg]);
                positions_rad.push(std::array::from_fn(|j| q0[j] + delta[j] * s));
                velocities_rad_s.push(std::array::from_fn(|j| delta[j] * ds));
            }
            None => {
                positions_rad.push(waypoints[0]);
                velocities_rad_s.push([0.0; 6]);
            }
        }
    }
    if let (Some(last), Some(v)) = (positions_rad.last_mut(), velocities_rad_s.last_mut()) {
        *last = *waypoints.last().unwrap_or(last);
        *v = [0.0; 6];
    }
    Ok(TimedTrajectory {
        dt_s,
        duration_s,
        positions_rad,
        velocities_rad_s,
        waypoints: waypoints.to_vec(),
        waypoint_times_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn respects_limits_and_ends_on_the_waypoints() {
        let wps = [
            [0.0; 6],
            [1.0, -0.5, 0.2, 0.0, 0.0, 0.0],
            [1.0, -0.5, 0.2, 0.0, 0.0, 0.0],
            [1.01, -0.5, 0.2, 0.0, 0.0, 0.0],
            [-1.0, 0.5, 0.0, 2.0, 0.0, 0.0],
        ];
        let v = [1.0; 6];
        let a = [2.0; 6];
        let tr = time_parameterize(&wps, &v, &a, 500.0).unwrap();
        assert_eq!(tr.positions_rad.first(), Some(&wps[0]));
        assert_eq!(tr.positions_rad.last(), Some(&wps[4]));
        for (k, q) in tr.velocities_rad_s.iter().enumerate() {
            for j in 0..6 {
                assert!(q[j].abs() <= v[j] + 1e-9, "sample {k} joint {j}: {}", q[j]);
            }
        }
        for w in tr.velocities_rad_s.windows(2) {
            for j in 0..6 {
                assert!(((w[1][j] - w[0][j]) / tr.dt_s).abs() <= a[j] + 1e-6);
            }
        }
        // Positions move no faster than the velocity limit between samples.
        for w in tr.positions_rad.windows(2) {
            for j in 0..6 {
                assert!((w[1][j] - w[0][j]).abs() <= v[j] * tr.dt_s + 1e-9);
            }
        }
        // Every waypoint is passed at its time.
        for (w, t) in tr.waypoints.iter().zip(&tr.waypoint_times_s) {
            let k = (t / tr.dt_s).round() as usize;
            let q = tr.positions_rad[k.min(tr.positions_rad.len() - 1)];
            for j in 0..6 {
                assert!((q[j] - w[j]).abs() <= v[j] * tr.dt_s + 1e-9);
            }
        }
        // Segment 1 -> 2 (1.0 rad at 1 rad/s, 2 rad/s^2): 1.5 s trapezoid.
        assert!((tr.waypoint_times_s[1] - 1.5).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_limits() {
        assert!(time_parameterize(&[[0.0; 6]], &[0.0; 6], &[1.0; 6], 500.0).is_err());
        assert!(time_parameterize(&[], &[1.0; 6], &[1.0; 6], 500.0).is_err());
        assert!(time_parameterize(&[[0.0; 6]], &[1.0; 6], &[1.0; 6], f64::NAN).is_err());
        let single = time_parameterize(&[[0.5; 6]], &[1.0; 6], &[1.0; 6], 500.0).unwrap();
        assert_eq!(single.positions_rad, vec![[0.5; 6]]);
    }
}
