//! Plane geometry: points, arc-length-parametrised polylines, oriented rectangles.

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct Vec2 {
    pub x: f64,
    pub y: f64,
}

impl Vec2 {
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }

    pub fn from_angle(angle_rad: f64) -> Self {
        Self::new(angle_rad.cos(), angle_rad.sin())
    }

    pub fn plus(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x + o.x, self.y + o.y)
    }

    pub fn minus(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x - o.x, self.y - o.y)
    }

    pub fn scale(self, k: f64) -> Vec2 {
        Vec2::new(self.x * k, self.y * k)
    }

    pub fn dot(self, o: Vec2) -> f64 {
        self.x * o.x + self.y * o.y
    }

    pub fn cross(self, o: Vec2) -> f64 {
        self.x * o.y - self.y * o.x
    }

    pub fn norm(self) -> f64 {
        self.x.hypot(self.y)
    }

    pub fn distance(self, o: Vec2) -> f64 {
        self.minus(o).norm()
    }

    pub fn lerp(self, o: Vec2, t: f64) -> Vec2 {
        self.plus(o.minus(self).scale(t))
    }
}

/// Position and heading on a path.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Pose {
    pub position: Vec2,
    pub heading_rad: f64,
}

/// A polyline with cumulative arc length, so that a vehicle's state is one number `s`.
#[derive(Clone, Debug)]
pub struct Path {
    points: Vec<Vec2>,
    /// `cumulative_m[i]` is the arc length at `points[i]`.
    cumulative_m: Vec<f64>,
}

impl Path {
    /// Builds a path, dropping repeated points. Needs at least two distinct points.
    pub fn new(points: Vec<Vec2>) -> Self {
        let mut clean: Vec<Vec2> = Vec::with_capacity(points.len());
        for p in points {
            if clean.last().is_none_or(|last| last.distance(p) > 1e-9) {
                clean.push(p);
            }
        }
        assert!(clean.len() >= 2, "a path needs two distinct points");
        let mut cumulative_m = Vec::with_capacity(clean.len());
        let mut total = 0.0;
        cumulative_m.push(0.0);
        for pair in clean.windows(2) {
            total += pair[0].distance(pair[1]);
            cumulative_m.push(total);
        }
        Self {
            points: clean,
            cumulative_m,
        }
    }

    pub fn length_m(&self) -> f64 {
        *self.cumulative_m.last().unwrap_or(&0.0)
    }

    pub fn points(&self) -> &[Vec2] {
        &self.points
    }

    pub fn cumulative_m(&self) -> &[f64] {
        &self.cumulative_m
    }

    /// Index `i` of the segment `[points[i], points[i+1]]` that holds arc length `s`.
    fn segment_at(&self, s: f64) -> usize {
        let last = self.points.len() - 2;
        // partition_point gives the first index with cumulative > s.
        let upper = self.cumulative_m.partition_point(|&c| c <= s);
        upper.saturating_sub(1).min(last)
    }

    /// Pose at arc length `s`; beyond either end the first/last segment is extended.
    pub fn pose_at(&self, s: f64) -> Pose {
        let i = self.segment_at(s);
        let a = self.points[i];
        let b = self.points[i + 1];
        let seg_len = self.cumulative_m[i + 1] - self.cumulative_m[i];
        let t = (s - self.cumulative_m[i]) / seg_len;
        let d = b.minus(a);
        Pose {
            position: a.lerp(b, t),
            heading_rad: d.y.atan2(d.x),
        }
    }

    /// Nearest point of the path to `p`: (arc length, distance).
    pub fn project(&self, p: Vec2) -> (f64, f64) {
        let mut best = (0.0, f64::INFINITY);
        for i in 0..self.points.len() - 1 {
            let a = self.points[i];
            let d = self.points[i + 1].minus(a);
            let len2 = d.dot(d);
            let t = (p.minus(a).dot(d) / len2).clamp(0.0, 1.0);
            let q = a.plus(d.scale(t));
            let dist = q.distance(p);
            if dist < best.1 {
                best = (self.cumulative_m[i] + t * len2.sqrt(), dist);
            }
        }
        best
    }

    /// Nearest point of the path to `p` among arc lengths in `[s_from, s_to]`: (arc length,
    /// distance). Tracks a vehicle along a path that comes back near itself (a roundabout's
    /// entry and exit), where the nearest point overall may lie on the wrong stretch.
    pub fn project_between(&self, p: Vec2, s_from: f64, s_to: f64) -> (f64, f64) {
        let (lo, hi) = (s_from.max(0.0), s_to.min(self.length_m()));
        if lo > hi {
            return self.project(p);
        }
        let mut best = (lo, f64::INFINITY);
        for i in self.segment_at(lo)..=self.segment_at(hi) {
            let a = self.points[i];
            let d = self.points[i + 1].minus(a);
            let len = d.norm();
            let along = (p.minus(a).dot(d) / (len * len)).clamp(0.0, 1.0) * len;
            let s = (self.cumulative_m[i] + along).clamp(lo, hi);
            let dist = self.pose_at(s).position.distance(p);
            if dist < best.1 {
                best = (s, dist);
            }
        }
        best
    }

    /// Heading of the segment at arc length `s`.
    pub fn heading_at(&self, s: f64) -> f64 {
        self.pose_at(s).heading_rad
    }
}

/// Samples a cubic Bézier curve into points spaced about `spacing_m` apart.
pub fn cubic_bezier(p0: Vec2, p1: Vec2, p2: Vec2, p3: Vec2, spacing_m: f64) -> Vec<Vec2> {
    let rough = p0.distance(p1) + p1.distance(p2) + p2.distance(p3);
    let n = ((rough / spacing_m).ceil() as usize).max(2);
    (0..=n)
        .map(|k| {
            let t = k as f64 / n as f64;
            let u = 1.0 - t;
            p0.scale(u * u * u)
                .plus(p1.scale(3.0 * u * u * t))
                .plus(p2.scale(3.0 * u * t * t))
                .plus(p3.scale(t * t * t))
        })
        .collect()
}

/// A smooth curve leaving `from` along `from_heading` and arriving at `to` along `to_heading`.
/// For a 90 degree turn between points equidistant from the corner it is within 0.03 % of a
/// circular arc (control arms of 0.5523 r).
pub fn smooth_connector(
    from: Vec2,
    from_heading_rad: f64,
    to: Vec2,
    to_heading_rad: f64,
    spacing_m: f64,
) -> Vec<Vec2> {
    let chord = from.distance(to);
    let turn = wrap_angle(to_heading_rad - from_heading_rad).abs();
    // Arm length that reproduces a circular arc of this turn angle: (4/3) tan(turn/4) r,
    // with r = chord / (2 sin(turn/2)); for a straight line a third of the chord.
    let arm = if turn < 1e-6 {
        chord / 3.0
    } else {
        let radius = chord / (2.0 * (turn / 2.0).sin());
        4.0 / 3.0 * (turn / 4.0).tan() * radius
    };
    let p1 = from.plus(Vec2::from_angle(from_heading_rad).scale(arm));
    let p2 = to.minus(Vec2::from_angle(to_heading_rad).scale(arm));
    cubic_bezier(from, p1, p2, to, spacing_m)
}

/// Points of a circular arc, counter-clockwise from `start_deg` to `end_deg` (end > start),
/// sampled at whole multiples of `step_deg` so that two arcs of one circle share vertices.
pub fn ccw_arc(
    center: Vec2,
    radius_m: f64,
    start_deg: f64,
    end_deg: f64,
    step_deg: f64,
) -> Vec<Vec2> {
    let mut angles = vec![start_deg];
    let mut k = (start_deg / step_deg).floor() + 1.0;
    while k * step_deg < end_deg - 1e-9 {
        angles.push(k * step_deg);
        k += 1.0;
    }
    angles.push(end_deg);
    angles
        .into_iter()
        .map(|deg| center.plus(Vec2::from_angle(deg.to_radians()).scale(radius_m)))
        .collect()
}

/// Angle wrapped to (-pi, pi].
pub fn wrap_angle(angle_rad: f64) -> f64 {
    let mut a = angle_rad % std::f64::consts::TAU;
    if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    } else if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    }
    a
}

/// Intersection of segments `a0-a1` and `b0-b1`: (t along a, u along b), both in [0, 1].
pub fn segment_intersection(a0: Vec2, a1: Vec2, b0: Vec2, b1: Vec2) -> Option<(f64, f64)> {
    let r = a1.minus(a0);
    let q = b1.minus(b0);
    let denom = r.cross(q);
    if denom.abs() < 1e-12 {
        return None;
    }
    let w = b0.minus(a0);
    let t = w.cross(q) / denom;
    let u = w.cross(r) / denom;
    ((0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u)).then_some((t, u))
}

/// A vehicle footprint: centre, heading, length along the heading and width across it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedRect {
    pub center: Vec2,
    pub heading_rad: f64,
    pub length_m: f64,
    pub width_m: f64,
}

impl OrientedRect {
    fn axes(&self) -> (Vec2, Vec2) {
        let along = Vec2::from_angle(self.heading_rad);
        (along, Vec2::new(-along.y, along.x))
    }

    /// Half-extent of the rectangle's projection onto unit vector `axis`.
    fn projected_radius(&self, axis: Vec2) -> f64 {
        let (along, across) = self.axes();
        0.5 * self.length_m * along.dot(axis).abs() + 0.5 * self.width_m * across.dot(axis).abs()
    }

    /// True when the two rectangles share interior area (separating-axis test). Touching
    /// edges do not count.
    pub fn overlaps(&self, other: &OrientedRect) -> bool {
        let bound = 0.5 * (self.length_m.hypot(self.width_m) + other.length_m.hypot(other.width_m));
        let offset = other.center.minus(self.center);
        if offset.norm() >= bound {
            return false;
        }
        let (a1, a2) = self.axes();
        let (b1, b2) = other.axes();
        [a1, a2, b1, b2].into_iter().all(|axis| {
            offset.dot(axis).abs() < self.projected_radius(axis) + other.projected_radius(axis)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

    fn rect(x: f64, y: f64, heading: f64) -> OrientedRect {
        OrientedRect {
            center: Vec2::new(x, y),
            heading_rad: heading,
            length_m: 4.0,
            width_m: 2.0,
        }
    }

    #[test]
    fn path_pose_follows_arc_length() {
        let path = Path::new(vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(10.0, 0.0),
            Vec2::new(10.0, 10.0),
        ]);
        assert!((path.length_m() - 20.0).abs() < 1e-12);
        let p = path.pose_at(15.0);
        assert!((p.position.x - 10.0).abs() < 1e-12 && (p.position.y - 5.0).abs() < 1e-12);
        assert!((p.heading_rad - FRAC_PI_2).abs() < 1e-12);
        let before = path.pose_at(-2.0);
        assert!((before.position.x + 2.0).abs() < 1e-12);
        let (s, d) = path.project(Vec2::new(12.0, 4.0));
        assert!((s - 14.0).abs() < 1e-12 && (d - 2.0).abs() < 1e-12);
        // Near the corner, the window decides which leg a point is taken to be on.
        let (s, _) = path.project_between(Vec2::new(9.0, 1.0), 0.0, 9.5);
        assert!((s - 9.0).abs() < 1e-12, "{s}");
        let (s, _) = path.project_between(Vec2::new(9.0, 1.0), 10.5, 20.0);
        assert!((s - 11.0).abs() < 1e-12, "{s}");
    }

    #[test]
    fn connector_approximates_quarter_circle() {
        // Quarter turn of radius 17.5 about (15, 15), like a left turn at the intersection.
        let pts = smooth_connector(
            Vec2::new(-2.5, 15.0),
            -FRAC_PI_2,
            Vec2::new(15.0, -2.5),
            0.0,
            0.25,
        );
        let centre = Vec2::new(15.0, 15.0);
        for p in &pts {
            assert!((p.distance(centre) - 17.5).abs() < 0.02, "{p:?}");
        }
    }

    #[test]
    fn rectangles_overlap_and_near_miss() {
        let a = rect(0.0, 0.0, 0.0);
        // Nose to tail with 0.1 m gap: no overlap; 0.1 m into each other: overlap.
        assert!(!a.overlaps(&rect(4.1, 0.0, 0.0)));
        assert!(a.overlaps(&rect(3.9, 0.0, 0.0)));
        // Side by side in adjacent lanes 2.05 m apart: miss.
        assert!(!a.overlaps(&rect(0.0, 2.05, 0.0)));
        // Perpendicular T: the other's nose 0.05 m short of a's side, then 0.05 m into it.
        assert!(!a.overlaps(&rect(0.0, 3.05, FRAC_PI_2)));
        assert!(a.overlaps(&rect(0.0, 2.95, FRAC_PI_2)));
        // Rotated 45 degrees: its corner reaches 2.12 m; bounding boxes overlap, shapes do not.
        let diag = rect(3.0 + 2.13, 1.0 + 0.0, FRAC_PI_4);
        assert!(!a.overlaps(&diag));
        assert!(a.overlaps(&rect(3.5, 1.0, FRAC_PI_4)));
        // Symmetric.
        assert_eq!(
            a.overlaps(&rect(3.5, 1.0, FRAC_PI_4)),
            rect(3.5, 1.0, FRAC_PI_4).overlaps(&a)
        );
    }

    #[test]
    fn segments_cross() {
        let hit = segment_intersection(
            Vec2::new(-1.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(0.0, -1.0),
            Vec2::new(0.0, 1.0),
        );
        assert_eq!(hit, Some((0.5, 0.5)));
        assert!(
            segment_intersection(
                Vec2::new(0.0, 0.0),
                Vec2::new(1.0, 0.0),
                Vec2::new(0.0, 1.0),
                Vec2::new(1.0, 1.0)
            )
            .is_none()
        );
    }
}
