//! The three scenarios of the paper: routes as arc-length paths, stop lines, exits, and every
//! conflict between two routes computed from the geometry.
//!
//! Layout (right-hand traffic, metres, origin at the junction centre), equivalent to the
//! reference implementation's:
//! - Intersection: four arms 100 m long, two inbound lanes per arm with centres 2.5 m and
//!   7.5 m from the axis, junction box |x|, |y| < 15 m. Entries `n2 n3 e2 e3 s2 s3 w2 w3`
//!   (arm, then lane: 2 = inner at 2.5 m, 3 = outer at 7.5 m), each with a left, straight and
//!   right exit. Left turns end in the inner outbound lane, right turns in the outer one,
//!   straight routes keep their lane.
//! - Roundabout: ring of centre-line radius 17.5 m (road edges 15 m and 20 m), driven
//!   counter-clockwise; arms on the axes with lane centres at +-2.5 m, 100 m long. Entries
//!   west and south; exits east/north from the west, east/north/west from the south.
//! - Merge: main road along y = 2.5 m from x = 0 to 200 m; an on-ramp starting at
//!   (42.5, -10) joins it with an S-curve between x = 75 and 100 m.

use crate::geometry::{Path, Vec2, ccw_arc, segment_intersection, smooth_connector, wrap_angle};
use ipc_schema::{ConflictKind, ScenarioKind};
use std::f64::consts::{FRAC_PI_2, PI};
use std::sync::{Arc, OnceLock};

/// Spacing of sampled curve points.
const CURVE_SPACING_M: f64 = 0.5;
/// Two routes closer than this are taken to be the same lane.
const SAME_LANE_TOLERANCE_M: f64 = 0.02;
/// Step of the samples compared when looking for shared lanes.
const SHARED_SAMPLE_STEP_M: f64 = 0.25;
/// Shared stretches shorter than this are touch points, not shared lanes.
const MIN_SHARED_LENGTH_M: f64 = 1.0;
/// Gap between a stop line and the first conflict zone behind it.
const STOP_LINE_CLEARANCE_M: f64 = 0.5;
/// Crossings at angles flatter than this are the tangential end of a merge.
const MIN_CROSSING_ANGLE_RAD: f64 = 0.1;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Turn {
    Left,
    Straight,
    Right,
}

/// One way through a scenario.
#[derive(Clone, Debug)]
pub struct Route {
    pub name: String,
    /// Entry arm (or road), used to keep spawned vehicles on different approaches.
    pub entry: String,
    pub turn: Turn,
    pub path: Path,
    /// Arc length of the stop (yield) line: a yielding vehicle's front stops here.
    pub stop_line_s: f64,
    /// Arc length at which the vehicle has left the junction area.
    pub exit_s: f64,
}

/// A point where two routes cross or merge, with the arc length on each.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConflictPoint {
    pub kind: ConflictKind,
    /// Where the first route meets the conflict.
    pub point: Vec2,
    /// Where the second route meets it (the same point for a crossing; for a merge the two
    /// lanes are a vehicle width apart there).
    pub point_on_second: Vec2,
    /// Arc length on the first route of the pair.
    pub s_first: f64,
    /// Arc length on the second route of the pair.
    pub s_second: f64,
}

/// A stretch where two routes use the same lane; `s_second = s_first + offset`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SharedSection {
    pub s_first_start: f64,
    pub s_first_end: f64,
    pub s_second_start: f64,
    pub s_second_end: f64,
}

impl SharedSection {
    /// Maps an arc length on the second route into the first route's arc length.
    pub fn second_to_first(&self, s_second: f64) -> f64 {
        s_second - self.s_second_start + self.s_first_start
    }
}

/// How two routes relate, seen from the first route of the pair.
#[derive(Clone, Debug, Default)]
pub struct RoutePair {
    /// Sorted by `s_first`.
    pub conflicts: Vec<ConflictPoint>,
    pub shared: Vec<SharedSection>,
}

impl RoutePair {
    fn swapped(&self) -> RoutePair {
        RoutePair {
            conflicts: {
                let mut c: Vec<ConflictPoint> = self
                    .conflicts
                    .iter()
                    .map(|c| ConflictPoint {
                        kind: c.kind,
                        point: c.point_on_second,
                        point_on_second: c.point,
                        s_first: c.s_second,
                        s_second: c.s_first,
                    })
                    .collect();
                c.sort_by(|a, b| a.s_first.total_cmp(&b.s_first));
                c
            },
            shared: self
                .shared
                .iter()
                .map(|s| SharedSection {
                    s_first_start: s.s_second_start,
                    s_first_end: s.s_second_end,
                    s_second_start: s.s_first_start,
                    s_second_end: s.s_first_end,
                })
                .collect(),
        }
    }
}

#[derive(Debug)]
pub struct Scenario {
    pub kind: ScenarioKind,
    pub routes: Vec<Route>,
    /// `pairs[a * n + b]`: route `a` against route `b`.
    pairs: Vec<RoutePair>,
}

impl Scenario {
    /// The scenario geometry, built once per process and shared.
    pub fn get(kind: ScenarioKind) -> Arc<Scenario> {
        static CACHE: [OnceLock<Arc<Scenario>>; 3] =
            [OnceLock::new(), OnceLock::new(), OnceLock::new()];
        CACHE[kind.code() as usize]
            .get_or_init(|| Arc::new(Scenario::build(kind)))
            .clone()
    }

    pub fn build(kind: ScenarioKind) -> Scenario {
        let routes = match kind {
            ScenarioKind::Intersection => intersection_routes(),
            ScenarioKind::Roundabout => roundabout_routes(),
            ScenarioKind::Merge => merge_routes(),
        };
        Scenario::from_routes(kind, routes)
    }

    /// A scenario of any routes (a co-simulated network's): every conflict between two of
    /// them from their geometry, and each stop line moved clear of the first conflict zone on
    /// its route, as for the paper's three. `kind` says which of the three it plays as (the
    /// memory block the Actor retrieves from).
    pub fn from_routes(kind: ScenarioKind, mut routes: Vec<Route>) -> Scenario {
        let n = routes.len();
        let mut pairs = vec![RoutePair::default(); n * n];
        for a in 0..n {
            for b in (a + 1)..n {
                let pair = relate(&routes[a].path, &routes[b].path);
                pairs[b * n + a] = pair.swapped();
                pairs[a * n + b] = pair;
            }
        }
        // A vehicle waiting at its line must be clear of every conflict zone on its route
        // (at the roundabout the ring's zone reaches past the painted yield line).
        for (a, route) in routes.iter_mut().enumerate() {
            let first_zone = (0..n)
                .flat_map(|b| pairs[a * n + b].conflicts.iter())
                .map(|c| c.s_first - crate::kinematics::CONFLICT_ZONE_HALF_M)
                .fold(f64::INFINITY, f64::min);
            route.stop_line_s = route.stop_line_s.min(first_zone - STOP_LINE_CLEARANCE_M);
        }
        Scenario {
            kind,
            routes,
            pairs,
        }
    }

    pub fn route_index(&self, name: &str) -> Option<usize> {
        self.routes.iter().position(|r| r.name == name)
    }

    pub fn pair(&self, a: usize, b: usize) -> &RoutePair {
        &self.pairs[a * self.routes.len() + b]
    }

    /// Whether route `a` has the right of way over route `b` at conflict `c` (as seen from a).
    ///
    /// Merge: the vehicle already in the junction (the merge lies farther past its own stop
    /// line: the ring, the main road, the through lane) has priority. Crossing: straight
    /// before right before left turns; between equal manoeuvres the vehicle coming from the
    /// other's right goes first.
    pub fn has_priority(&self, a: usize, b: usize, c: &ConflictPoint) -> bool {
        let (ra, rb) = (&self.routes[a], &self.routes[b]);
        match c.kind {
            ConflictKind::Merging => c.s_first - ra.stop_line_s >= c.s_second - rb.stop_line_s,
            _ => {
                let rank = |t: Turn| match t {
                    Turn::Straight => 0,
                    Turn::Right => 1,
                    Turn::Left => 2,
                };
                if rank(ra.turn) != rank(rb.turn) {
                    return rank(ra.turn) < rank(rb.turn);
                }
                // a comes from b's right when a's heading is b's turned counter-clockwise.
                let ha = ra.path.heading_at(c.s_first - 10.0);
                let hb = rb.path.heading_at(c.s_second - 10.0);
                wrap_angle(ha - hb) > 0.0
            }
        }
    }
}

/// Shared lanes and crossing points of two paths.
fn relate(first: &Path, second: &Path) -> RoutePair {
    let (shared, mut conflicts) = shared_sections(first, second);
    conflicts.extend(crossings(first, second, &shared));
    conflicts.sort_by(|a, b| a.s_first.total_cmp(&b.s_first));
    RoutePair { conflicts, shared }
}

/// Runs of sample indices of `first` lying on `second` in the same direction, as inclusive
/// `(start, end)` index pairs into `samples`.
fn runs_on_second(first: &Path, second: &Path, samples: &[f64]) -> Vec<(usize, usize)> {
    let mut run_start: Option<usize> = None;
    let mut runs = Vec::new();
    for (i, &s1) in samples.iter().enumerate() {
        let pose = first.pose_at(s1);
        let (s2, d) = second.project(pose.position);
        let same_direction = wrap_angle(pose.heading_rad - second.heading_at(s2)).abs() < 0.5;
        let on = d < SAME_LANE_TOLERANCE_M && same_direction;
        match (on, run_start) {
            (true, None) => run_start = Some(i),
            (false, Some(start)) => {
                runs.push((start, i - 1));
                run_start = None;
            }
            _ => {}
        }
    }
    if let Some(start) = run_start {
        runs.push((start, samples.len() - 1));
    }
    runs
}

/// The stretches `first` shares with `second` (same lane, same direction), in order along
/// `first`, with the merging conflict at the start of each one that is not a common entry.
fn shared_sections(first: &Path, second: &Path) -> (Vec<SharedSection>, Vec<ConflictPoint>) {
    let mut shared = Vec::new();
    let mut merges = Vec::new();
    // Shared stretches: runs of samples of `first` lying on `second`, in the same direction.
    let samples: Vec<f64> = {
        let n = (first.length_m() / SHARED_SAMPLE_STEP_M).ceil() as usize;
        (0..=n)
            .map(|k| (k as f64 * SHARED_SAMPLE_STEP_M).min(first.length_m()))
            .collect()
    };
    for (start, end) in runs_on_second(first, second, &samples) {
        let (s1_start, s1_end) = (samples[start], samples[end]);
        if s1_end - s1_start < MIN_SHARED_LENGTH_M {
            continue;
        }
        let (s2_start, _) = second.project(first.pose_at(s1_start).position);
        let (s2_end, _) = second.project(first.pose_at(s1_end).position);
        let section = SharedSection {
            s_first_start: s1_start,
            s_first_end: s1_end,
            s_second_start: s2_start,
            s_second_end: s2_end,
        };
        // Starting together is a common entry (following), not a merge.
        let common_entry = section.s_first_start < 1e-6 && section.s_second_start < 1e-6;
        if !common_entry {
            // Lanes that join tangentially touch long before they coincide: the conflict is
            // where they come within a vehicle width of each other.
            let s_first = converge_point(first, second, section.s_first_start);
            let s_second = converge_point(second, first, section.s_second_start);
            merges.push(ConflictPoint {
                kind: ConflictKind::Merging,
                point: first.pose_at(s_first).position,
                point_on_second: second.pose_at(s_second).position,
                s_first,
                s_second,
            });
        }
        shared.push(section);
    }
    (shared, merges)
}

/// Crossings of `first` and `second`: proper segment intersections away from the `shared`
/// stretches, in segment order, skipping any within a metre (along `first`) of one found.
fn crossings(first: &Path, second: &Path, shared: &[SharedSection]) -> Vec<ConflictPoint> {
    let near_shared = |s1: f64| {
        shared
            .iter()
            .any(|sec| s1 > sec.s_first_start - 2.0 && s1 < sec.s_first_end + 2.0)
    };
    let pts = first.points();
    let cum = first.cumulative_m();
    let pts2 = second.points();
    let cum2 = second.cumulative_m();
    let mut crossings: Vec<ConflictPoint> = Vec::new();
    for i in 0..pts.len() - 1 {
        for j in 0..pts2.len() - 1 {
            let Some((t, u)) = segment_intersection(pts[i], pts[i + 1], pts2[j], pts2[j + 1])
            else {
                continue;
            };
            let d1 = pts[i + 1].minus(pts[i]);
            let d2 = pts2[j + 1].minus(pts2[j]);
            let angle = (d1.cross(d2) / (d1.norm() * d2.norm())).asin().abs();
            if angle < MIN_CROSSING_ANGLE_RAD {
                continue;
            }
            let s1 = cum[i] + t * d1.norm();
            let s2 = cum2[j] + u * d2.norm();
            if near_shared(s1) || crossings.iter().any(|c| (c.s_first - s1).abs() < 1.0) {
                continue;
            }
            let point = pts[i].lerp(pts[i + 1], t);
            crossings.push(ConflictPoint {
                kind: ConflictKind::Crossing,
                point,
                point_on_second: point,
                s_first: s1,
                s_second: s2,
            });
        }
    }
    crossings
}

/// Walking back along `path` from `s_joined`, the last arc length still within one vehicle
/// width of `other`.
fn converge_point(path: &Path, other: &Path, s_joined: f64) -> f64 {
    let mut s = s_joined;
    while s > 0.0 {
        let next = (s - 0.05).max(0.0);
        if other.project(path.pose_at(next).position).1 >= crate::kinematics::VEHICLE_WIDTH_M {
            break;
        }
        s = next;
    }
    s
}

/// First arc length at which `inside` turns false after having been true, plus `margin_m`.
fn exit_arc_length(path: &Path, inside: impl Fn(Vec2) -> bool, margin_m: f64) -> f64 {
    let mut entered = false;
    let mut s = 0.0;
    while s < path.length_m() {
        let p = path.pose_at(s).position;
        if inside(p) {
            entered = true;
        } else if entered {
            return (s + margin_m).min(path.length_m());
        }
        s += 0.25;
    }
    path.length_m()
}

/// First arc length at which `inside` becomes true.
fn entry_arc_length(path: &Path, inside: impl Fn(Vec2) -> bool) -> f64 {
    let mut s = 0.0;
    while s < path.length_m() {
        if inside(path.pose_at(s).position) {
            return s;
        }
        s += 0.05;
    }
    path.length_m()
}

const ARM_LENGTH_M: f64 = 100.0;
const BOX_HALF_M: f64 = 15.0;

/// Unit vector pointing from the centre along an arm, by compass letter.
fn arm_direction(arm: char) -> f64 {
    match arm {
        'e' => 0.0,
        'n' => FRAC_PI_2,
        'w' => PI,
        _ => -FRAC_PI_2, // 's'
    }
}

/// Point on an arm at distance `along` from the centre and lateral offset `right_of_inbound`
/// measured to the right of a vehicle driving towards the centre.
fn arm_point(arm: char, along: f64, right_of_inbound: f64) -> Vec2 {
    let out = Vec2::from_angle(arm_direction(arm));
    let inbound_heading = out.scale(-1.0);
    // Right of heading (hx, hy) is (hy, -hx).
    let right = Vec2::new(inbound_heading.y, -inbound_heading.x);
    out.scale(along).plus(right.scale(right_of_inbound))
}

fn intersection_routes() -> Vec<Route> {
    let arms = ['n', 'e', 's', 'w'];
    let lanes = [(2, 2.5), (3, 7.5)];
    let inside_box = |p: Vec2| p.x.abs() < BOX_HALF_M && p.y.abs() < BOX_HALF_M;
    let mut routes = Vec::new();
    for (arm_index, &arm) in arms.iter().enumerate() {
        for &(lane_id, offset) in &lanes {
            for turn in [Turn::Left, Turn::Straight, Turn::Right] {
                // `arms` runs clockwise: coming in from the north (heading south) a left
                // turn leaves to the east, the next arm clockwise.
                let exit_arm = match turn {
                    Turn::Straight => arms[(arm_index + 2) % 4],
                    Turn::Left => arms[(arm_index + 1) % 4],
                    Turn::Right => arms[(arm_index + 3) % 4],
                };
                let exit_offset = match turn {
                    Turn::Straight => offset,
                    Turn::Left => 2.5,
                    Turn::Right => 7.5,
                };
                let start = arm_point(arm, ARM_LENGTH_M, offset);
                let box_in = arm_point(arm, BOX_HALF_M, offset);
                let heading_in = arm_direction(arm) + PI;
                // Outbound lane: right of a vehicle driving away from the centre is left of
                // an inbound one.
                let box_out = arm_point(exit_arm, BOX_HALF_M, -exit_offset);
                let end = arm_point(exit_arm, ARM_LENGTH_M, -exit_offset);
                let heading_out = arm_direction(exit_arm);
                let mut pts = vec![start];
                pts.extend(smooth_connector(
                    box_in,
                    heading_in,
                    box_out,
                    heading_out,
                    CURVE_SPACING_M,
                ));
                pts.push(end);
                let path = Path::new(pts);
                let stop_line_s = entry_arc_length(&path, inside_box) - 1.0;
                let exit_s = exit_arc_length(&path, inside_box, 5.0);
                let turn_name = match turn {
                    Turn::Left => "left",
                    Turn::Straight => "straight",
                    Turn::Right => "right",
                };
                routes.push(Route {
                    name: format!("{arm}{lane_id}-{turn_name}"),
                    entry: arm.to_string(),
                    turn,
                    path,
                    stop_line_s,
                    exit_s,
                });
            }
        }
    }
    routes
}

const RING_RADIUS_M: f64 = 17.5;
const RING_OUTER_M: f64 = 20.0;
/// Where the entry and exit curves meet the arms, from the centre.
const ROUNDABOUT_CONNECTOR_M: f64 = 30.0;
/// Angle between an arm and the ring point where its entry curve joins the ring.
const RING_JOIN_OFFSET_DEG: f64 = 30.0;

fn roundabout_routes() -> Vec<Route> {
    let centre = Vec2::new(0.0, 0.0);
    let ring_point = |deg: f64| Vec2::from_angle(deg.to_radians()).scale(RING_RADIUS_M);
    let ring_heading = |deg: f64| deg.to_radians() + FRAC_PI_2;
    let arm_deg = |arm: char| arm_direction(arm).to_degrees().rem_euclid(360.0);
    let on_ring_area = |p: Vec2| p.norm() < RING_OUTER_M;
    let mut routes = Vec::new();
    let plans: [(char, &[char]); 2] = [('w', &['e', 'n']), ('s', &['e', 'n', 'w'])];
    for (entry, exits) in plans {
        for &exit in exits {
            let join = arm_deg(entry) + RING_JOIN_OFFSET_DEG;
            let mut leave = arm_deg(exit) - RING_JOIN_OFFSET_DEG;
            while leave <= join {
                leave += 360.0;
            }
            let start = arm_point(entry, ARM_LENGTH_M, 2.5);
            let connector_in = arm_point(entry, ROUNDABOUT_CONNECTOR_M, 2.5);
            let heading_in = arm_direction(entry) + PI;
            let connector_out = arm_point(exit, ROUNDABOUT_CONNECTOR_M, -2.5);
            let end = arm_point(exit, ARM_LENGTH_M, -2.5);
            let mut pts = vec![start];
            pts.extend(smooth_connector(
                connector_in,
                heading_in,
                ring_point(join),
                ring_heading(join),
                CURVE_SPACING_M,
            ));
            pts.extend(ccw_arc(centre, RING_RADIUS_M, join, leave, 1.0));
            pts.extend(smooth_connector(
                ring_point(leave),
                ring_heading(leave),
                connector_out,
                arm_direction(exit),
                CURVE_SPACING_M,
            ));
            pts.push(end);
            let path = Path::new(pts);
            // The yield line sits 1 m outside the ring's outer edge.
            let stop_line_s = entry_arc_length(&path, |p| p.norm() < RING_OUTER_M + 1.0);
            let exit_s = exit_arc_length(&path, on_ring_area, 5.0);
            let turn = match (entry, exit) {
                ('w', 'e') | ('s', 'n') => Turn::Straight,
                ('s', 'e') => Turn::Right,
                _ => Turn::Left,
            };
            routes.push(Route {
                name: format!("{entry}-{exit}"),
                entry: entry.to_string(),
                turn,
                path,
                stop_line_s,
                exit_s,
            });
        }
    }
    routes
}

/// Stop lines of the merge, as arc lengths on each road (the reference's values).
const MERGE_MAIN_STOP_LINE_M: f64 = 75.0;
const MERGE_RAMP_STOP_LINE_M: f64 = 40.0;

fn merge_routes() -> Vec<Route> {
    let main = Path::new(vec![Vec2::new(0.0, 2.5), Vec2::new(200.0, 2.5)]);
    let mut ramp_pts = vec![Vec2::new(42.5, -10.0)];
    ramp_pts.extend(smooth_connector(
        Vec2::new(75.0, -10.0),
        0.0,
        Vec2::new(100.0, 2.5),
        0.0,
        CURVE_SPACING_M,
    ));
    ramp_pts.push(Vec2::new(200.0, 2.5));
    let ramp = Path::new(ramp_pts);
    let past_merge = |path: &Path| exit_arc_length(path, |p| p.x < 110.0, 0.0);
    vec![
        Route {
            name: "main".into(),
            entry: "main".into(),
            turn: Turn::Straight,
            exit_s: past_merge(&main),
            path: main,
            stop_line_s: MERGE_MAIN_STOP_LINE_M,
        },
        Route {
            name: "ramp".into(),
            entry: "ramp".into(),
            turn: Turn::Left,
            exit_s: past_merge(&ramp),
            path: ramp,
            stop_line_s: MERGE_RAMP_STOP_LINE_M,
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn conflicts(s: &Scenario, a: &str, b: &str) -> Vec<ConflictPoint> {
        let ia = s.route_index(a).expect("route a");
        let ib = s.route_index(b).expect("route b");
        s.pair(ia, ib).conflicts.clone()
    }

    fn near(p: Vec2, x: f64, y: f64, tol: f64) -> bool {
        (p.x - x).abs() < tol && (p.y - y).abs() < tol
    }

    #[test]
    fn intersection_has_24_routes_with_sane_lines() {
        let s = Scenario::build(ScenarioKind::Intersection);
        assert_eq!(s.routes.len(), 24);
        for r in &s.routes {
            // Stop line 1 m before the box: 84 m from the arm end.
            assert!(
                (r.stop_line_s - 84.0).abs() < 0.1,
                "{} {}",
                r.name,
                r.stop_line_s
            );
            assert!(r.exit_s > r.stop_line_s + 15.0, "{} {}", r.name, r.exit_s);
        }
    }

    #[test]
    fn intersection_crossings_match_hand_computed_points() {
        let s = Scenario::build(ScenarioKind::Intersection);
        // Southbound from the north inner lane runs down x = -2.5; eastbound from the west
        // inner lane runs along y = -2.5: they cross at (-2.5, -2.5).
        let c = conflicts(&s, "n2-straight", "w2-straight");
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].kind, ConflictKind::Crossing);
        assert!(near(c[0].point, -2.5, -2.5, 1e-6), "{:?}", c[0].point);
        // Arc lengths: 100 - (-2.5)... the north route starts at y = 100, so 102.5 m.
        assert!((c[0].s_first - 102.5).abs() < 1e-6);
        assert!((c[0].s_second - 97.5).abs() < 1e-6);
        // North outer lane (x = -7.5) against the east outer lane (y = 7.5, westbound).
        let c = conflicts(&s, "n3-straight", "e3-straight");
        assert_eq!(c.len(), 1);
        assert!(near(c[0].point, -7.5, 7.5, 1e-6), "{:?}", c[0].point);
        // Opposite straights never meet.
        assert!(conflicts(&s, "n2-straight", "s2-straight").is_empty());
        // A left turn from the north inner lane (quarter circle of radius 17.5 about (15, 15))
        // crosses the northbound inner straight x = 2.5 where (x-15)^2 + (y-15)^2 = 17.5^2:
        // y = 15 - sqrt(17.5^2 - 12.5^2) = 2.752.
        let c = conflicts(&s, "n2-left", "s2-straight");
        assert_eq!(c.len(), 1);
        assert!(near(
            c[0].point,
            2.5,
            15.0 - (17.5f64.powi(2) - 12.5f64.powi(2)).sqrt(),
            0.05
        ));
    }

    #[test]
    fn intersection_merge_into_same_lane() {
        let s = Scenario::build(ScenarioKind::Intersection);
        // West outer straight goes east along y = -7.5; the south outer right turn (quarter
        // circle of radius 7.5 about (15, -15)) ends in the same lane at the box edge. They
        // conflict from where the straight comes within 2 m of the arc:
        // sqrt((x - 15)^2 + 7.5^2) - 7.5 = 2, x = 15 - sqrt(34) = 9.17; on the arc from where
        // it comes within 2 m of the line: y = -9.5, x = 15 - sqrt(26) = 9.90. (Tolerance:
        // the curve is sampled every 0.5 m and the search walks in 5 cm steps.)
        let c = conflicts(&s, "w3-straight", "s3-right");
        let merges: Vec<_> = c
            .iter()
            .filter(|c| c.kind == ConflictKind::Merging)
            .collect();
        assert_eq!(merges.len(), 1, "{c:?}");
        assert!(
            near(merges[0].point, 15.0 - 34f64.sqrt(), -7.5, 0.15),
            "{:?}",
            merges[0].point
        );
        assert!(
            near(merges[0].point_on_second, 15.0 - 26f64.sqrt(), -9.5, 0.15),
            "{:?}",
            merges[0].point_on_second
        );
        let ia = s.route_index("w3-straight").expect("route");
        let ib = s.route_index("s3-right").expect("route");
        assert_eq!(s.pair(ia, ib).shared.len(), 1);
        // Priority: the straight route keeps the lane.
        assert!(s.has_priority(ia, ib, &s.pair(ia, ib).conflicts[0]));
        assert!(!s.has_priority(ib, ia, &s.pair(ib, ia).conflicts[0]));
    }

    #[test]
    fn roundabout_entries_merge_on_the_ring() {
        let s = Scenario::build(ScenarioKind::Roundabout);
        assert_eq!(s.routes.len(), 5);
        // The south entry joins the ring at 300 degrees; the conflict starts on the ring where
        // the entry curve comes within a vehicle width (2 m) of it.
        for west in ["w-e", "w-n"] {
            for south in ["s-e", "s-n", "s-w"] {
                let c = conflicts(&s, west, south);
                assert_eq!(c.len(), 1, "{west} {south}: {c:?}");
                assert_eq!(c[0].kind, ConflictKind::Merging);
                let angle = c[0]
                    .point
                    .y
                    .atan2(c[0].point.x)
                    .to_degrees()
                    .rem_euclid(360.0);
                assert!((c[0].point.norm() - 17.5).abs() < 0.01, "{:?}", c[0].point);
                assert!((280.0..300.0).contains(&angle), "{angle}");
                let iw = s.route_index(west).expect("route");
                let is = s.route_index(south).expect("route");
                assert!((s.routes[is].path.project(c[0].point).1 - 2.0).abs() < 0.06);
                // Traffic on the ring has the right of way.
                assert!(s.has_priority(iw, is, &c[0]));
            }
        }
        for r in &s.routes {
            // At or outside the yield line 1 m beyond the ring's edge, and clear of the zone.
            let p = r.path.pose_at(r.stop_line_s).position;
            assert!(p.norm() > 20.9, "{}: {:?}", r.name, p);
            for other in 0..s.routes.len() {
                let idx = s.route_index(&r.name).expect("route");
                for c in &s.pair(idx, other).conflicts {
                    assert!(
                        r.stop_line_s
                            <= c.s_first - crate::kinematics::CONFLICT_ZONE_HALF_M - 0.5 + 1e-9
                    );
                }
            }
        }
    }

    #[test]
    fn merge_joins_at_x_100() {
        let s = Scenario::build(ScenarioKind::Merge);
        let c = conflicts(&s, "main", "ramp");
        assert_eq!(c.len(), 1, "{c:?}");
        assert_eq!(c[0].kind, ConflictKind::Merging);
        // On the main road where the ramp's S-curve comes within 2 m (ramp at y = 0.5).
        assert!(
            (c[0].point.y - 2.5).abs() < 1e-9 && (85.0..100.0).contains(&c[0].point.x),
            "{:?}",
            c[0].point
        );
        let ramp = &s.routes[1].path;
        assert!((ramp.project(c[0].point).1 - 2.0).abs() < 0.06);
        assert!((ramp.pose_at(c[0].s_second).position.y - 0.5).abs() < 0.06);
        assert!(s.has_priority(0, 1, &c[0]));
        assert!(!s.has_priority(1, 0, &s.pair(1, 0).conflicts[0]));
    }

    #[test]
    fn pair_tables_are_symmetric() {
        for kind in ScenarioKind::ALL {
            let s = Scenario::build(*kind);
            for a in 0..s.routes.len() {
                for b in 0..s.routes.len() {
                    let ab = &s.pair(a, b).conflicts;
                    let ba = &s.pair(b, a).conflicts;
                    assert_eq!(ab.len(), ba.len());
                }
            }
        }
    }
}
