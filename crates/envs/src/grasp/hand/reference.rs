//! The closing simulation as it stood before its optimisation, kept as the test reference: one
//! pass over the cloud pushing each finger's candidates, then per finger a proximal scan, a
//! coupled-distal scan and a breakaway scan over every candidate, each pruned by the angular
//! lower bound alone, and one k-d tree nearest-point query per finger point. The optimised
//! [`BarrettHand::close`] must return exactly the same [`Closing`]. The closed form
//! [`circle_entry`] was not changed by the optimisation and is shared.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::Isometry3;

use super::*;

impl BarrettHand {
    /// The reference [`BarrettHand::close`].
    pub(crate) fn close_reference(
        &self,
        cloud: &ClosingCloud,
        pose: &Isometry3<f64>,
        spread: f64,
    ) -> Result<Closing, EnvError> {
        self.check_angle("spread", spread, self.params.spread_max)?;
        let mut joints = [FingerJoints::default(); 3];
        let mut bufs: [Vec<PlanePoint>; 3] = Default::default();
        self.candidates_reference(cloud, pose, spread, &mut bufs);
        for (j, buf) in joints.iter_mut().zip(&bufs) {
            *j = self.close_finger_reference(buf);
        }
        let points = self.finger_points(spread, &joints)?;
        let c = self.params.contact_distance + CONTACT_SLACK;
        let mut contacts = [false; FINGER_POINTS];
        let mut finger_touches = [false; 3];
        for (k, p) in points.iter().enumerate() {
            contacts[k] = cloud.nearest_distance(&(pose * p)) <= c;
            finger_touches[k / POINTS_PER_FINGER] |= contacts[k];
        }
        Ok(Closing {
            joints,
            contacts,
            finger_touches,
        })
    }

    /// The reference candidate pass.
    fn candidates_reference(
        &self,
        cloud: &ClosingCloud,
        pose: &Isometry3<f64>,
        spread: f64,
        bufs: &mut [Vec<PlanePoint>; 3],
    ) {
        let p = &self.params;
        let c = p.contact_distance;
        let reach2 = (p.proximal_length + p.distal_length + c).powi(2);
        // Palm-from-world: x_palm = Rᵀ (x − t).
        let r = pose.rotation.to_rotation_matrix().into_inner();
        let t = pose.translation.vector;
        let rt = r.transpose();
        let o = -(rt * t);
        let m = [
            [rt[(0, 0)], rt[(0, 1)], rt[(0, 2)]],
            [rt[(1, 0)], rt[(1, 1)], rt[(1, 2)]],
            [rt[(2, 0)], rt[(2, 1)], rt[(2, 2)]],
        ];
        // Per finger: the proximal joint `j`, the outward direction `u` and the plane normal
        // `w = u × z = (u_y, −u_x, 0)`, all in the palm plane.
        let fingers: [(f64, f64, f64, f64); 3] = std::array::from_fn(|f| {
            let (j, u) = self.finger_base(f, spread);
            (j.x, j.y, u.x, u.y)
        });
        for b in bufs.iter_mut() {
            b.clear();
        }
        for q in &cloud.rows {
            let x = m[0][0] * q[0] + m[0][1] * q[1] + m[0][2] * q[2] + o.x;
            let y = m[1][0] * q[0] + m[1][1] * q[1] + m[1][2] * q[2] + o.y;
            let z = m[2][0] * q[0] + m[2][1] * q[1] + m[2][2] * q[2] + o.z;
            for (buf, &(jx, jy, ux, uy)) in bufs.iter_mut().zip(&fingers) {
                let (dx, dy) = (x - jx, y - jy);
                let h = dx * uy - dy * ux;
                if h.abs() > c {
                    continue;
                }
                let d2 = dx * dx + dy * dy + z * z;
                if d2 <= reach2 {
                    let (a, b) = (z, -(dx * ux + dy * uy));
                    buf.push(PlanePoint {
                        a,
                        b,
                        h2: h * h,
                        rho: (a * a + b * b).sqrt(),
                    });
                }
            }
        }
    }

    /// The reference finger closing.
    fn close_finger_reference(&self, buf: &[PlanePoint]) -> FingerJoints {
        let p = &self.params;
        let c = p.contact_distance;
        // Phase 1: the coupled drive, θ from 0 to proximal_max with φ = θ/3. The proximal
        // points first (closed form), so that their first contact bounds the distal search.
        let theta_max = p.proximal_max;
        // A candidate whose lower bound on its contact angle lies past the best contact found so
        // far is skipped (visiting candidates in order of that bound, even by a counting sort,
        // measured slower than the work it saved on object-sized clouds). A point within
        // c of a candidate lies within μ = asin(c/ρ) ≤ (π/2)(c/ρ) of its polar angle α, and a
        // proximal point at angle θ has polar angle θ: no proximal contact before α − μ. A
        // distal point's polar angle is at most θ + off_max: no distal contact before
        // α − μ − off_max. α is taken in [0, 2π) (near 2π the bound reaches back to 0) and
        // comes from the approximation, widened by its error bound.
        let bound = |q: &PlanePoint, off: f64| {
            let mu = if q.rho > c { FRAC_PI_2 * c / q.rho } else { PI } + ATAN2_APPROX_ERROR;
            let alpha = atan2_approx(q.b, q.a);
            let alpha = if alpha < 0.0 { alpha + TAU } else { alpha };
            if alpha + mu >= TAU {
                0.0
            } else {
                (alpha - mu - off).max(0.0)
            }
        };
        let reach_p2 = (self.point_arc(PROXIMAL_POINTS - 1) + c).powi(2);
        let mut theta_prox = f64::INFINITY;
        for q in buf.iter() {
            if q.rho * q.rho + q.h2 > reach_p2 {
                continue;
            }
            let lo = bound(q, 0.0);
            if lo > theta_prox.min(theta_max) {
                continue;
            }
            let alpha = q.b.atan2(q.a);
            for k in 0..PROXIMAL_POINTS {
                let hi = theta_prox.min(theta_max);
                if let Some(th) = circle_entry(self.point_arc(k), q.rho, alpha, q.h2, c, lo, hi) {
                    theta_prox = theta_prox.min(th);
                }
            }
        }
        // The distal points' angular offset from the proximal link, atan2(t sin ω, L_p + t cos ω)
        // with ω = bend + θ/3, grows with t and ω while ω ≤ π/2: its largest value is at t = L_d,
        // θ = proximal_max. Past π/2 we give up the angular bound.
        let omega_max = p.distal_bend + theta_max / 3.0;
        let off_max = if omega_max <= PI / 2.0 {
            (p.distal_length * omega_max.sin())
                .atan2(p.proximal_length + p.distal_length * omega_max.cos())
        } else {
            PI
        };
        let ring_lo2 = (self
            .rings
            .iter()
            .map(|r| r[1])
            .fold(f64::INFINITY, f64::min)
            - c)
            .max(0.0)
            .powi(2);
        let mut theta_dist = f64::INFINITY;
        for q in buf.iter() {
            if q.rho * q.rho + q.h2 < ring_lo2 {
                continue;
            }
            let hi = theta_dist.min(theta_prox).min(theta_max);
            let lo = bound(q, off_max);
            if lo > hi {
                continue;
            }
            if let Some(th) = self.coupled_entry_reference(q, lo, hi) {
                theta_dist = theta_dist.min(th);
            }
        }
        if theta_dist < theta_prox && theta_dist <= theta_max {
            // The distal link touched first: the finger stops.
            return FingerJoints {
                proximal: theta_dist,
                distal: theta_dist / 3.0,
            };
        }
        // Breakaway: the proximal link stops (blocked, or at its limit); the distal closes alone.
        let theta = theta_prox.min(theta_max);
        let (ka, kb) = (
            p.proximal_length * theta.cos(),
            p.proximal_length * theta.sin(),
        );
        let psi0 = theta + p.distal_bend + theta / 3.0;
        let psi_max = theta + p.distal_bend + p.distal_max;
        let mut psi = psi_max;
        let reach_d2 = (p.distal_length + c).powi(2);
        for q in buf.iter() {
            let (a, b) = (q.a - ka, q.b - kb);
            let rho2 = a * a + b * b;
            if rho2 > reach_d2 {
                continue;
            }
            let rho = rho2.sqrt();
            let alpha = b.atan2(a);
            for k in PROXIMAL_POINTS..POINTS_PER_FINGER {
                let t = self.point_arc(k) - p.proximal_length;
                if let Some(ps) = circle_entry(t, rho, alpha, q.h2, c, psi0, psi) {
                    psi = psi.min(ps);
                }
            }
        }
        FingerJoints {
            proximal: theta,
            // Untouched, the distal link ends exactly at its limit (no round trip through ψ).
            distal: if psi < psi_max {
                (psi - theta - p.distal_bend).clamp(theta / 3.0, p.distal_max)
            } else {
                p.distal_max
            },
        }
    }

    /// The reference coupled-drive search.
    fn coupled_entry_reference(&self, q: &PlanePoint, lo: f64, hi: f64) -> Option<f64> {
        let p = &self.params;
        let c = p.contact_distance;
        let dist = (q.rho * q.rho + q.h2).sqrt();
        // Points whose ring of radii misses the candidate by more than c never touch it.
        let mut ts = [0.0; POINTS_PER_FINGER - PROXIMAL_POINTS];
        let mut n = 0;
        let mut t_max: f64 = 0.0;
        for &[t, r_lo, r_hi] in &self.rings {
            if dist >= r_lo - c && dist <= r_hi + c {
                ts[n] = t;
                n += 1;
                t_max = t_max.max(t);
            }
        }
        if n == 0 {
            return None;
        }
        // |dP/dθ| ≤ L_p + t · d(4θ/3)/dθ.
        let speed = p.proximal_length + t_max * 4.0 / 3.0;
        let mut theta = lo;
        loop {
            let (st, ct) = theta.sin_cos();
            let (sp, cp) = (theta * (4.0 / 3.0) + p.distal_bend).sin_cos();
            let (ka, kb) = (p.proximal_length * ct - q.a, p.proximal_length * st - q.b);
            let d2 = ts[..n]
                .iter()
                .map(|&t| (ka + t * cp).powi(2) + (kb + t * sp).powi(2))
                .fold(f64::INFINITY, f64::min);
            let gap = (d2 + q.h2).sqrt() - c;
            if gap <= ADVANCE_TOLERANCE {
                return Some(theta);
            }
            theta += gap / speed;
            if theta > hi {
                return None;
            }
        }
    }
}
