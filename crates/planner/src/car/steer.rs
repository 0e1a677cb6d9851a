//! Exact shortest paths of a car without obstacles: Dubins (forward only; Dubins 1957, the
//! closed forms of Shkel and Lumelsky 2001) and Reeds–Shepp (forward and reverse; Reeds and
//! Shepp 1990, the 48 words as families CSC, CCC, CCCC, CCSC and CCSCC with their time-flip,
//! reflection and backwards forms, and the paper's two corrected typos, as OMPL implements them).
//!
//! Lengths are those of the reference point's curve, in the poses' units. They are checked
//! against OMPL 1.5's state spaces on random pose pairs (`tests/planners.rs`).

use lodestar_world::Pose;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Which way a path may drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Motion {
    /// Forward only, shortest paths by Dubins.
    Dubins,
    /// Forward and reverse, shortest paths by Reeds and Shepp.
    ReedsShepp,
}

impl Motion {
    pub fn name(self) -> &'static str {
        match self {
            Self::Dubins => "dubins",
            Self::ReedsShepp => "reeds-shepp",
        }
    }

    /// The shortest path from `a` to `b` with turning radius `radius`.
    pub fn path(self, a: Pose, b: Pose, radius: f64) -> SteerPath {
        match self {
            Self::Dubins => dubins(a, b, radius),
            Self::ReedsShepp => reeds_shepp(a, b, radius),
        }
    }

    /// The length of [`Motion::path`], without building its segments' poses.
    #[inline]
    pub fn distance(self, a: Pose, b: Pose, radius: f64) -> f64 {
        self.path(a, b, radius).length()
    }
}

/// Whether every forward or forward-and-reverse path from `a` to `b` at turning radius `radius`
/// is longer than `length`, by two lower bounds: the straight line, and the arc its heading
/// change takes (arcs alone turn the car, one radian per `radius` travelled). Cheap next to
/// [`Motion::distance`].
#[inline]
pub fn longer_than(a: Pose, b: Pose, radius: f64, length: f64) -> bool {
    let turn = lodestar_world::normalize_angle(b.theta - a.theta).abs();
    radius * turn > length || a.point().distance_squared(b.point()) > length * length
}

/// One piece of a path: a left or right arc of the turning radius, or a straight line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Turn {
    Left,
    Straight,
    Right,
}

/// A shortest path: up to five pieces, each with a signed length in units of the turning radius
/// (negative: driven in reverse).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteerPath {
    start: Pose,
    radius: f64,
    pieces: [(Turn, f64); 5],
    count: usize,
    /// Sum of the pieces' absolute lengths, in radius units.
    normalized: f64,
}

impl SteerPath {
    fn new(start: Pose, radius: f64, words: &[(Turn, f64)]) -> Self {
        let mut pieces = [(Turn::Straight, 0.0); 5];
        pieces[..words.len()].copy_from_slice(words);
        let normalized = words.iter().map(|w| w.1.abs()).sum();
        Self { start, radius, pieces, count: words.len(), normalized }
    }

    /// One arc (or, `Straight`, a line) of signed length `length` cells on a circle of
    /// `radius`: a motion primitive of a lattice search.
    pub fn single(start: Pose, radius: f64, turn: Turn, length: f64) -> Self {
        Self::new(start, radius, &[(turn, length / radius)])
    }

    /// The end pose.
    pub fn end(&self) -> Pose {
        self.pose_at(self.length())
    }

    /// Length travelled by the reference point.
    #[inline]
    pub fn length(&self) -> f64 {
        self.normalized * self.radius
    }

    pub fn start(&self) -> Pose {
        self.start
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// The pieces, each with its signed length in cells.
    pub fn pieces(&self) -> impl Iterator<Item = (Turn, f64)> + '_ {
        self.pieces[..self.count].iter().map(|&(t, l)| (t, l * self.radius))
    }

    /// Whether any piece is driven in reverse.
    pub fn reverses(&self) -> bool {
        self.pieces[..self.count].iter().any(|p| p.1 < 0.0)
    }

    /// The pose after travelling `s` along the path (clamped to `[0, length]`).
    pub fn pose_at(&self, s: f64) -> Pose {
        self.local_at(s).place(self.start)
    }

    /// [`SteerPath::pose_at`] in the start's frame. It depends on the pieces alone, so a motion
    /// primitive's poses can be computed once and placed at every start, bit for bit the same.
    pub fn local_at(&self, s: f64) -> LocalPose {
        let mut left = (s / self.radius).clamp(0.0, self.normalized);
        // Unit-radius frame at the start: x forward, y to the left.
        let (mut x, mut y, mut phi) = (0.0f64, 0.0f64, 0.0f64);
        for &(turn, len) in &self.pieces[..self.count] {
            if left <= 0.0 {
                break;
            }
            let v = len.signum() * len.abs().min(left);
            left -= v.abs();
            match turn {
                Turn::Left => {
                    x += (phi + v).sin() - phi.sin();
                    y += -(phi + v).cos() + phi.cos();
                    phi += v;
                }
                Turn::Right => {
                    x += -(phi - v).sin() + phi.sin();
                    y += (phi - v).cos() - phi.cos();
                    phi -= v;
                }
                Turn::Straight => {
                    x += v * phi.cos();
                    y += v * phi.sin();
                }
            }
        }
        LocalPose { x: x * self.radius, y: y * self.radius, phi }
    }

    /// Poses every `step` or closer along the path, both ends included.
    pub fn poses(&self, step: f64) -> Vec<Pose> {
        let n = (self.length() / step).ceil().max(1.0) as usize;
        (0..=n).map(|i| self.pose_at(self.length() * i as f64 / n as f64)).collect()
    }
}

/// A pose relative to a path's start ([`SteerPath::local_at`]): forward, left, and the turn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalPose {
    x: f64,
    y: f64,
    phi: f64,
}

impl LocalPose {
    /// This pose from `start`.
    #[inline]
    pub fn place(self, start: Pose) -> Pose {
        self.place_turned(start, start.theta.sin_cos())
    }

    /// [`LocalPose::place`] given `start.theta.sin_cos()`, for placing many poses at one start.
    #[inline]
    pub fn place_turned(self, start: Pose, (s0, c0): (f64, f64)) -> Pose {
        Pose::new(start.x + c0 * self.x - s0 * self.y, start.y + s0 * self.x + c0 * self.y, start.theta + self.phi)
    }
}

/// An angle in [0, 2π).
#[inline]
fn mod_tau(a: f64) -> f64 {
    let v = a % TAU;
    if v < 0.0 { v + TAU } else { v }
}

/// An angle in [−π, π] (Reeds–Shepp's closed forms are stated with it).
#[inline]
fn mod_pi(a: f64) -> f64 {
    let v = a % TAU;
    if v < -PI {
        v + TAU
    } else if v > PI {
        v - TAU
    } else {
        v
    }
}

/// Where `b` lies in `a`'s frame, scaled to a unit turning radius.
#[inline]
fn relative(a: Pose, b: Pose, radius: f64) -> (f64, f64, f64) {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let (s, c) = a.theta.sin_cos();
    ((c * dx + s * dy) / radius, (-s * dx + c * dy) / radius, b.theta - a.theta)
}

/// The shortest forward-only path (the best of the six Dubins words).
pub fn dubins(a: Pose, b: Pose, radius: f64) -> SteerPath {
    use Turn::{Left as L, Right as R, Straight as S};
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let d = dx.hypot(dy) / radius;
    let th = if d > 0.0 { dy.atan2(dx) } else { 0.0 };
    let alpha = mod_tau(a.theta - th);
    let beta = mod_tau(b.theta - th);
    if d < 1e-10 && (alpha - beta).abs() < 1e-10 {
        return SteerPath::new(a, radius, &[(L, 0.0), (S, d), (L, 0.0)]);
    }
    let (sa, ca) = alpha.sin_cos();
    let (sb, cb) = beta.sin_cos();
    let cab = (alpha - beta).cos();
    let mut best: Option<([Turn; 3], [f64; 3])> = None;
    let mut offer = |word: [Turn; 3], t: f64, p: f64, q: f64| {
        if best.is_none_or(|(_, l)| t + p + q < l[0] + l[1] + l[2]) {
            best = Some((word, [t, p, q]));
        }
    };
    // LSL
    let tmp = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb);
    if tmp >= DUBINS_ZERO {
        let theta = (cb - ca).atan2(d + sa - sb);
        offer([L, S, L], mod_tau(theta - alpha), tmp.max(0.0).sqrt(), mod_tau(beta - theta));
    }
    // RSR
    let tmp = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa);
    if tmp >= DUBINS_ZERO {
        let theta = (ca - cb).atan2(d - sa + sb);
        offer([R, S, R], mod_tau(alpha - theta), tmp.max(0.0).sqrt(), mod_tau(theta - beta));
    }
    // RSL
    let tmp = d * d - 2.0 + 2.0 * cab - 2.0 * d * (sa + sb);
    if tmp >= DUBINS_ZERO {
        let p = tmp.max(0.0).sqrt();
        let theta = (ca + cb).atan2(d - sa - sb) - 2.0f64.atan2(p);
        offer([R, S, L], mod_tau(alpha - theta), p, mod_tau(beta - theta));
    }
    // LSR
    let tmp = -2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb);
    if tmp >= DUBINS_ZERO {
        let p = tmp.max(0.0).sqrt();
        let theta = (-ca - cb).atan2(d + sa + sb) - (-2.0f64).atan2(p);
        offer([L, S, R], mod_tau(theta - alpha), p, mod_tau(theta - beta));
    }
    // RLR
    let tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0;
    if tmp.abs() < 1.0 {
        let p = TAU - tmp.acos();
        let theta = (ca - cb).atan2(d - sa + sb);
        let t = mod_tau(alpha - theta + 0.5 * p);
        offer([R, L, R], t, p, mod_tau(alpha - beta - t + p));
    }
    // LRL
    let tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0;
    if tmp.abs() < 1.0 {
        let p = TAU - tmp.acos();
        let theta = (cb - ca).atan2(d + sa - sb);
        let t = mod_tau(-alpha + theta + 0.5 * p);
        offer([L, R, L], t, p, mod_tau(beta - alpha - t + p));
    }
    let (word, len) = best.expect("LSL or RSR always exists");
    SteerPath::new(a, radius, &[(word[0], len[0]), (word[1], len[1]), (word[2], len[2])])
}

/// OMPL's tolerance for a Dubins word's discriminant.
const DUBINS_ZERO: f64 = -1e-7;

const ZERO: f64 = 10.0 * f64::EPSILON;

#[inline]
fn polar(x: f64, y: f64) -> (f64, f64) {
    (x.hypot(y), y.atan2(x))
}

#[inline]
fn tau_omega(u: f64, v: f64, xi: f64, eta: f64, phi: f64) -> (f64, f64) {
    let delta = mod_pi(u - v);
    let a = u.sin() - delta.sin();
    let b = u.cos() - delta.cos() - 1.0;
    let t1 = (eta * a - xi * b).atan2(xi * a + eta * b);
    let t2 = 2.0 * (delta.cos() - v.cos() - u.cos()) + 3.0;
    let tau = if t2 < 0.0 { mod_pi(t1 + PI) } else { mod_pi(t1) };
    (tau, mod_pi(tau - u + v - phi))
}

// Reeds and Shepp's formulas, numbered as in their paper; each gives (t, u, v) or nothing.

/// 8.1: L+ S+ L+.
fn lp_sp_lp(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (u, t) = polar(x - phi.sin(), y - 1.0 + phi.cos());
    if t >= -ZERO {
        let v = mod_pi(phi - t);
        if v >= -ZERO {
            return Some((t, u, v));
        }
    }
    None
}

/// 8.2: L+ S+ R+.
fn lp_sp_rp(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (u1, t1) = polar(x + phi.sin(), y - 1.0 - phi.cos());
    let u1 = u1 * u1;
    if u1 >= 4.0 {
        let u = (u1 - 4.0).sqrt();
        let theta = 2.0f64.atan2(u);
        let t = mod_pi(t1 + theta);
        let v = mod_pi(t - phi);
        if t >= -ZERO && v >= -ZERO {
            return Some((t, u, v));
        }
    }
    None
}

/// 8.3 and 8.4 (with the paper's typo corrected): L+ R− L.
fn lp_rm_l(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (u1, theta) = polar(x - phi.sin(), y - 1.0 + phi.cos());
    if u1 <= 4.0 {
        let u = -2.0 * (0.25 * u1).asin();
        let t = mod_pi(theta + 0.5 * u + PI);
        let v = mod_pi(phi - t + u);
        if t >= -ZERO && u <= ZERO {
            return Some((t, u, v));
        }
    }
    None
}

/// 8.7: L+ R+ L− R−.
fn lp_rup_lum_rm(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (xi, eta) = (x + phi.sin(), y - 1.0 - phi.cos());
    let rho = 0.25 * (2.0 + xi.hypot(eta));
    if rho <= 1.0 {
        let u = rho.acos();
        let (t, v) = tau_omega(u, -u, xi, eta, phi);
        if t >= -ZERO && v <= ZERO {
            return Some((t, u, v));
        }
    }
    None
}

/// 8.8: L+ R− L− R+.
fn lp_rum_lum_rp(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (xi, eta) = (x + phi.sin(), y - 1.0 - phi.cos());
    let rho = (20.0 - xi * xi - eta * eta) / 16.0;
    if (0.0..=1.0).contains(&rho) {
        let u = -rho.acos();
        if u >= -FRAC_PI_2 {
            let (t, v) = tau_omega(u, u, xi, eta, phi);
            if t >= -ZERO && v >= -ZERO {
                return Some((t, u, v));
            }
        }
    }
    None
}

/// 8.9: L+ R−(π/2) S− L−.
fn lp_rm_sm_lm(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (rho, theta) = polar(x - phi.sin(), y - 1.0 + phi.cos());
    if rho >= 2.0 {
        let r = (rho * rho - 4.0).sqrt();
        let u = 2.0 - r;
        let t = mod_pi(theta + r.atan2(-2.0));
        let v = mod_pi(phi - FRAC_PI_2 - t);
        if t >= -ZERO && u <= ZERO && v <= ZERO {
            return Some((t, u, v));
        }
    }
    None
}

/// 8.10: L+ R−(π/2) S− R−.
fn lp_rm_sm_rm(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (xi, eta) = (x + phi.sin(), y - 1.0 - phi.cos());
    let (rho, theta) = polar(-eta, xi);
    if rho >= 2.0 {
        let t = theta;
        let u = 2.0 - rho;
        let v = mod_pi(t + FRAC_PI_2 - phi);
        if t >= -ZERO && u <= ZERO && v <= ZERO {
            return Some((t, u, v));
        }
    }
    None
}

/// 8.11 (with the paper's typo corrected): L+ R−(π/2) S− L−(π/2) R+.
fn lp_rm_s_lm_rp(x: f64, y: f64, phi: f64) -> Option<(f64, f64, f64)> {
    let (xi, eta) = (x + phi.sin(), y - 1.0 - phi.cos());
    let (rho, _) = polar(xi, eta);
    if rho >= 2.0 {
        let u = 4.0 - (rho * rho - 4.0).sqrt();
        if u <= ZERO {
            let t = mod_pi(((4.0 - u) * xi - 2.0 * eta).atan2(-2.0 * xi + (u - 4.0) * eta));
            let v = mod_pi(t - phi);
            if t >= -ZERO && v >= -ZERO {
                return Some((t, u, v));
            }
        }
    }
    None
}

/// The best word so far, in radius units.
struct Best {
    words: [(Turn, f64); 5],
    count: usize,
    length: f64,
}

impl Best {
    fn offer(&mut self, turns: &[Turn], lengths: &[f64]) {
        let length: f64 = lengths.iter().map(|l| l.abs()).sum();
        if length < self.length {
            self.length = length;
            self.count = turns.len();
            for (i, (&t, &l)) in turns.iter().zip(lengths).enumerate() {
                self.words[i] = (t, l);
            }
        }
    }
}

/// The shortest forward-and-reverse path (the best of Reeds and Shepp's 48 words).
pub fn reeds_shepp(a: Pose, b: Pose, radius: f64) -> SteerPath {
    use Turn::{Left as L, Right as R, Straight as S};
    let (x, y, phi) = relative(a, b, radius);
    let mut best = Best { words: [(S, 0.0); 5], count: 0, length: f64::INFINITY };
    let h = FRAC_PI_2;
    // Each family in its four forms: as is, time-flipped (x → −x, φ → −φ, lengths negated),
    // reflected (y → −y, φ → −φ, left and right swapped) and both.
    let flips = [(1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)];
    for (fx, fy) in flips {
        let sign = fx; // time flip negates every length
        let (xx, yy, pp) = (fx * x, fy * y, fx * fy * phi);
        let swap = |t: Turn| if fy < 0.0 { flip_turn(t) } else { t };
        let w = |turns: [Turn; 5], n: usize| -> [Turn; 5] {
            let mut out = turns;
            for t in out.iter_mut().take(n) {
                *t = swap(*t);
            }
            out
        };
        // CSC
        if let Some((t, u, v)) = lp_sp_lp(xx, yy, pp) {
            best.offer(&w([L, S, L, S, S], 3)[..3], &[sign * t, sign * u, sign * v]);
        }
        if let Some((t, u, v)) = lp_sp_rp(xx, yy, pp) {
            best.offer(&w([L, S, R, S, S], 3)[..3], &[sign * t, sign * u, sign * v]);
        }
        // CCC
        if let Some((t, u, v)) = lp_rm_l(xx, yy, pp) {
            best.offer(&w([L, R, L, S, S], 3)[..3], &[sign * t, sign * u, sign * v]);
        }
        // CCCC
        if let Some((t, u, v)) = lp_rup_lum_rm(xx, yy, pp) {
            best.offer(&w([L, R, L, R, S], 4)[..4], &[sign * t, sign * u, -sign * u, sign * v]);
        }
        if let Some((t, u, v)) = lp_rum_lum_rp(xx, yy, pp) {
            best.offer(&w([L, R, L, R, S], 4)[..4], &[sign * t, sign * u, sign * u, sign * v]);
        }
        // CCSC
        if let Some((t, u, v)) = lp_rm_sm_lm(xx, yy, pp) {
            best.offer(&w([L, R, S, L, S], 4)[..4], &[sign * t, -sign * h, sign * u, sign * v]);
        }
        if let Some((t, u, v)) = lp_rm_sm_rm(xx, yy, pp) {
            best.offer(&w([L, R, S, R, S], 4)[..4], &[sign * t, -sign * h, sign * u, sign * v]);
        }
        // CCSCC
        if let Some((t, u, v)) = lp_rm_s_lm_rp(xx, yy, pp) {
            best.offer(&w([L, R, S, L, R], 5), &[sign * t, -sign * h, sign * u, -sign * h, sign * v]);
        }
    }
    // The backwards forms of CCC and CCSC: the path from b to a, read in reverse order.
    let (s, c) = phi.sin_cos();
    let (xb, yb) = (x * c + y * s, x * s - y * c);
    for (fx, fy) in flips {
        let sign = fx;
        let (xx, yy, pp) = (fx * xb, fy * yb, fx * fy * phi);
        let swap = |t: Turn| if fy < 0.0 { flip_turn(t) } else { t };
        if let Some((t, u, v)) = lp_rm_l(xx, yy, pp) {
            best.offer(&[swap(L), swap(R), swap(L)], &[sign * v, sign * u, sign * t]);
        }
        if let Some((t, u, v)) = lp_rm_sm_lm(xx, yy, pp) {
            best.offer(&[swap(L), S, swap(R), swap(L)], &[sign * v, sign * u, -sign * h, sign * t]);
        }
        if let Some((t, u, v)) = lp_rm_sm_rm(xx, yy, pp) {
            best.offer(&[swap(R), S, swap(R), swap(L)], &[sign * v, sign * u, -sign * h, sign * t]);
        }
    }
    SteerPath::new(a, radius, &best.words[..best.count])
}

fn flip_turn(t: Turn) -> Turn {
    match t {
        Turn::Left => Turn::Right,
        Turn::Right => Turn::Left,
        Turn::Straight => Turn::Straight,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Pose, b: Pose) -> bool {
        (a.x - b.x).abs() < 1e-9
            && (a.y - b.y).abs() < 1e-9
            && lodestar_world::normalize_angle(a.theta - b.theta).abs() < 1e-9
    }

    #[test]
    fn paths_end_at_their_goal() {
        use rand::Rng;
        let mut rng = lodestar_world::rng::stream(3, &[]);
        for _ in 0..2000 {
            let mut pose =
                || Pose::new(rng.random_range(-30.0..30.0), rng.random_range(-30.0..30.0), rng.random_range(-PI..PI));
            let (a, b) = (pose(), pose());
            for motion in [Motion::Dubins, Motion::ReedsShepp] {
                let p = motion.path(a, b, 8.0);
                assert!(close(p.pose_at(0.0), a));
                assert!(close(p.pose_at(p.length()), b), "{motion:?} {a} → {b}: ends at {}", p.pose_at(p.length()));
                assert!(p.length() >= a.point().distance(b.point()) - 1e-9);
            }
            let rs = reeds_shepp(a, b, 8.0).length();
            assert!(rs <= dubins(a, b, 8.0).length() + 1e-9, "reversing never lengthens the shortest path");
        }
    }

    #[test]
    fn straight_ahead_is_the_distance() {
        let (a, b) = (Pose::new(1.0, 2.0, 0.3), Pose::new(1.0 + 10.0 * 0.3f64.cos(), 2.0 + 10.0 * 0.3f64.sin(), 0.3));
        assert!((dubins(a, b, 5.0).length() - 10.0).abs() < 1e-9);
        assert!((reeds_shepp(a, b, 5.0).length() - 10.0).abs() < 1e-9);
        // Straight behind: Reeds–Shepp reverses, Dubins must turn around.
        assert!((reeds_shepp(b, a, 5.0).length() - 10.0).abs() < 1e-9);
        assert!(reeds_shepp(b, a, 5.0).reverses());
        assert!(dubins(b, a, 5.0).length() > 10.0 + 5.0 * PI);
    }
}
