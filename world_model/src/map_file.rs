//! A map as a file: the routes of a network the simulator does not know (a SUMO network's),
//! so that perception matches tracks onto the same routes the world drives on.
//!
//! JSON: `{"format": 1, "scenario": "intersection", "routes": [{"name", "entry", "turn",
//! "points": [[x, y], ...], "stop_line_s", "exit_s"}]}`, coordinates in the map's local
//! frame (metres east and north of `[map] origin`). `actor-reasoner cosim map` writes one.

use crate::geometry::{Path, Vec2};
use crate::scenario::{Route, Scenario, Turn};
use ipc_schema::ScenarioKind;
use serde::{Deserialize, Serialize};

/// The format this build reads and writes.
pub const MAP_FORMAT: u32 = 1;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapRoute {
    pub name: String,
    pub entry: String,
    pub turn: Turn,
    pub points: Vec<[f64; 2]>,
    pub stop_line_s: f64,
    pub exit_s: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapFile {
    pub format: u32,
    /// Which of the paper's scenarios the map plays (the Actor's memory block).
    pub scenario: ScenarioKind,
    pub routes: Vec<MapRoute>,
}

#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("{path}: {detail}")]
    Bad { path: String, detail: String },
}

impl MapFile {
    /// The file of `scenario`'s routes.
    pub fn of(scenario: &Scenario) -> MapFile {
        MapFile {
            format: MAP_FORMAT,
            scenario: scenario.kind,
            routes: scenario
                .routes
                .iter()
                .map(|r| MapRoute {
                    name: r.name.clone(),
                    entry: r.entry.clone(),
                    turn: r.turn,
                    points: r.path.points().iter().map(|p| [p.x, p.y]).collect(),
                    stop_line_s: r.stop_line_s,
                    exit_s: r.exit_s,
                })
                .collect(),
        }
    }

    /// Reads and checks a map file: its format, finite numbers, two distinct points per
    /// route, stop line and exit on the route, no two routes of one name.
    pub fn load(path: &std::path::Path) -> Result<MapFile, MapError> {
        let bad = |detail: String| MapError::Bad {
            path: path.display().to_string(),
            detail,
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
        let map: MapFile = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        if map.format != MAP_FORMAT {
            return Err(bad(format!(
                "map format {}, this build reads {MAP_FORMAT}",
                map.format
            )));
        }
        if map.routes.is_empty() {
            return Err(bad("no routes".into()));
        }
        for (i, route) in map.routes.iter().enumerate() {
            let name = &route.name;
            if map.routes[..i].iter().any(|r| &r.name == name) {
                return Err(bad(format!("two routes named {name:?}")));
            }
            let finite = route.points.iter().flatten().all(|v| v.is_finite());
            let distinct = route
                .points
                .windows(2)
                .any(|w| (w[0][0] - w[1][0]).hypot(w[0][1] - w[1][1]) > 1e-9);
            if !finite || !distinct {
                return Err(bad(format!(
                    "route {name:?}: points must be finite, two of them distinct"
                )));
            }
            let length =
                Path::new(route.points.iter().map(|p| Vec2::new(p[0], p[1])).collect()).length_m();
            for (what, s) in [("stop_line_s", route.stop_line_s), ("exit_s", route.exit_s)] {
                if !(s.is_finite() && (0.0..=length + 1e-6).contains(&s)) {
                    return Err(bad(format!(
                        "route {name:?}: {what} {s} is not on the route (0 to {length:.1} m)"
                    )));
                }
            }
        }
        Ok(map)
    }

    /// The scenario of these routes, conflicts computed as for the built-in maps.
    pub fn scenario(&self) -> Scenario {
        let routes = self
            .routes
            .iter()
            .map(|r| Route {
                name: r.name.clone(),
                entry: r.entry.clone(),
                turn: r.turn,
                path: Path::new(r.points.iter().map(|p| Vec2::new(p[0], p[1])).collect()),
                stop_line_s: r.stop_line_s,
                exit_s: r.exit_s,
            })
            .collect();
        Scenario::from_routes(self.scenario, routes)
    }

    pub fn save(&self, path: &std::path::Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(path, text + "\n")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_map_round_trips_to_the_same_conflicts() {
        let merge = Scenario::build(ScenarioKind::Merge);
        let dir = std::env::temp_dir().join(format!("ar-map-{}", std::process::id()));
        std::fs::create_dir_all(&dir).ok();
        let path = dir.join("merge.json");
        MapFile::of(&merge).save(&path).expect("saved");
        let loaded = MapFile::load(&path).expect("loaded").scenario();
        assert_eq!(loaded.routes.len(), merge.routes.len());
        let (a, b) = (merge.pair(0, 1), loaded.pair(0, 1));
        assert_eq!(a.conflicts.len(), b.conflicts.len());
        for (x, y) in a.conflicts.iter().zip(&b.conflicts) {
            assert!((x.s_first - y.s_first).abs() < 1e-9 && (x.s_second - y.s_second).abs() < 1e-9);
        }
        assert_eq!(loaded.routes[1].stop_line_s, merge.routes[1].stop_line_s);
    }

    #[test]
    fn a_bad_map_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("ar-map-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).ok();
        let cases = [
            (
                r#"{"format": 2, "scenario": "merge", "routes": []}"#,
                "map format 2",
            ),
            (
                r#"{"format": 1, "scenario": "merge", "routes": []}"#,
                "no routes",
            ),
            (
                r#"{"format": 1, "scenario": "merge", "routes": [{"name": "a", "entry": "a", "turn": "straight", "points": [[0,0],[0,0]], "stop_line_s": 0, "exit_s": 0}]}"#,
                "two of them distinct",
            ),
            (
                r#"{"format": 1, "scenario": "merge", "routes": [{"name": "a", "entry": "a", "turn": "straight", "points": [[0,0],[10,0]], "stop_line_s": 12, "exit_s": 5}]}"#,
                "stop_line_s 12 is not on the route",
            ),
            (
                r#"{"format": 1, "scenario": "merge", "roads": []}"#,
                "unknown field",
            ),
        ];
        for (i, (text, needle)) in cases.iter().enumerate() {
            let path = dir.join(format!("{i}.json"));
            std::fs::write(&path, text).ok();
            let error = MapFile::load(&path).err().map(|e| e.to_string());
            assert!(
                error.as_deref().is_some_and(|e| e.contains(needle)),
                "{text}: {error:?}"
            );
        }
    }
}
