//! A SUMO route as one of our routes: its edges' lanes and the junction lanes between them
//! joined into one polyline, with its stop line, exit and turn, so that conflict points come
//! from the same geometry code as the simulator's (`world_model::scenario`).

use crate::CosimError;
use std::collections::BTreeMap;
use traci::{Client, Domain, Value, var};
use world_model::geometry::{Path, Vec2, wrap_angle};
use world_model::scenario::{Route, Turn};

/// Past its last junction a route's vehicle has left the junction area this far on.
const EXIT_MARGIN_M: f64 = 5.0;
/// A junction lane chain longer than this is a malformed network.
const MAX_INTERNAL_CHAIN: usize = 8;
/// A heading change beyond this through a route's junctions is a turn.
const TURN_RAD: f64 = 0.5;

/// A lane's outgoing connection.
#[derive(Clone, Debug)]
struct Link {
    approached: String,
    /// The junction lane it runs through ("" when it leads straight on).
    via: String,
}

/// Lane shapes, connections and edges, asked of SUMO once each.
#[derive(Default)]
pub struct LaneCache {
    shapes: BTreeMap<String, Vec<Vec2>>,
    links: BTreeMap<String, Vec<Link>>,
    edge_of: BTreeMap<String, String>,
    lane_count: BTreeMap<String, usize>,
}

/// A route's polyline and where along it it runs through junctions.
#[derive(Clone, Debug)]
pub struct RouteGeometry {
    pub points: Vec<Vec2>,
    /// (start, end) arc lengths of each stretch on junction lanes.
    pub junctions: Vec<(f64, f64)>,
}

fn route_error(edges: &[String], detail: impl Into<String>) -> CosimError {
    CosimError::Route {
        route: edges.join(" "),
        detail: detail.into(),
    }
}

impl LaneCache {
    fn shape(&mut self, client: &mut Client, lane: &str) -> Result<&[Vec2], CosimError> {
        if !self.shapes.contains_key(lane) {
            let value = client.get(Domain::Lane, var::SHAPE, lane)?;
            let Value::Polygon(points) = value else {
                return Err(CosimError::Answer {
                    what: format!("shape of lane {lane}"),
                    detail: format!("a {}", value.type_name()),
                });
            };
            let points = points.into_iter().map(|(x, y)| Vec2::new(x, y)).collect();
            self.shapes.insert(lane.to_string(), points);
        }
        Ok(self.shapes.get(lane).map(Vec::as_slice).unwrap_or(&[]))
    }

    fn links(&mut self, client: &mut Client, lane: &str) -> Result<Vec<Link>, CosimError> {
        if let Some(links) = self.links.get(lane) {
            return Ok(links.clone());
        }
        let value = client.get(Domain::Lane, var::LANE_LINKS, lane)?;
        let links = parse_links(&value).ok_or_else(|| CosimError::Answer {
            what: format!("connections of lane {lane}"),
            detail: format!("{value:?}"),
        })?;
        self.links.insert(lane.to_string(), links.clone());
        Ok(links)
    }

    fn edge_of(&mut self, client: &mut Client, lane: &str) -> Result<String, CosimError> {
        if let Some(edge) = self.edge_of.get(lane) {
            return Ok(edge.clone());
        }
        let value = client.get(Domain::Lane, var::LANE_EDGE_ID, lane)?;
        let edge = value.as_str().unwrap_or_default().to_string();
        self.edge_of.insert(lane.to_string(), edge.clone());
        Ok(edge)
    }

    fn lanes_of(&mut self, client: &mut Client, edge: &str) -> Result<Vec<String>, CosimError> {
        let count = match self.lane_count.get(edge) {
            Some(n) => *n,
            None => {
                let value = client.get(Domain::Edge, var::LANE_INDEX, edge)?;
                let n = match value {
                    Value::Int(n) if n > 0 => n as usize,
                    other => {
                        return Err(CosimError::Answer {
                            what: format!("lane count of edge {edge}"),
                            detail: format!("{other:?}"),
                        });
                    }
                };
                self.lane_count.insert(edge.to_string(), n);
                n
            }
        };
        Ok((0..count).map(|i| format!("{edge}_{i}")).collect())
    }

    /// The link from `lane` onto `edge`, if there is one.
    fn link_to(
        &mut self,
        client: &mut Client,
        lane: &str,
        edge: &str,
    ) -> Result<Option<Link>, CosimError> {
        for link in self.links(client, lane)? {
            if self.edge_of(client, &link.approached)? == edge {
                return Ok(Some(link));
            }
        }
        Ok(None)
    }

    /// The route through `edges`: on each edge the rightmost lane that connects onwards.
    pub fn route_geometry(
        &mut self,
        client: &mut Client,
        edges: &[String],
    ) -> Result<RouteGeometry, CosimError> {
        let Some(first) = edges.first() else {
            return Err(route_error(edges, "no edges"));
        };
        let mut lane = self.lane_towards(client, first, edges.get(1))?;
        let mut points: Vec<Vec2> = self.shape(client, &lane)?.to_vec();
        let mut junctions = Vec::new();
        for (k, edge) in edges.iter().enumerate().skip(1) {
            let link = self.link_to(client, &lane, edge)?.ok_or_else(|| {
                route_error(
                    edges,
                    format!("no connection from {} to {edge}", edges[k - 1]),
                )
            })?;
            let start = length_of(&points);
            let mut via = link.via.clone();
            let mut chain = 0;
            while !via.is_empty() {
                chain += 1;
                if chain > MAX_INTERNAL_CHAIN {
                    return Err(route_error(edges, format!("junction lanes loop at {via}")));
                }
                points.extend_from_slice(self.shape(client, &via)?);
                // A junction lane leads on through at most one more junction lane.
                via = self
                    .links(client, &via)?
                    .into_iter()
                    .find(|l| !l.via.is_empty())
                    .map(|l| l.via)
                    .unwrap_or_default();
            }
            junctions.push((start, length_of(&points)));
            lane = link.approached;
            if let Some(next) = edges.get(k + 1)
                && self.link_to(client, &lane, next)?.is_none()
            {
                // The vehicle changes to a lane that connects onwards: a kink in the polyline.
                lane = self.lane_towards(client, edge, Some(next))?;
            }
            points.extend_from_slice(self.shape(client, &lane)?);
        }
        Ok(RouteGeometry { points, junctions })
    }

    /// The rightmost lane of `edge` with a connection to `next` (any lane when there is no next).
    fn lane_towards(
        &mut self,
        client: &mut Client,
        edge: &str,
        next: Option<&String>,
    ) -> Result<String, CosimError> {
        let lanes = self.lanes_of(client, edge)?;
        if let Some(next) = next {
            for lane in &lanes {
                if self.link_to(client, lane, next)?.is_some() {
                    return Ok(lane.clone());
                }
            }
        }
        lanes
            .into_iter()
            .next()
            .ok_or_else(|| route_error(&[edge.to_string()], "an edge without lanes"))
    }
}

fn length_of(points: &[Vec2]) -> f64 {
    let mut total = 0.0;
    let mut last: Option<Vec2> = None;
    for p in points {
        if let Some(l) = last {
            total += l.distance(*p);
        }
        last = Some(*p);
    }
    total
}

/// SUMO's lane links: a compound of the count, then eight values per link (approached lane,
/// junction lane, priority, open, foe, state, direction, length).
fn parse_links(value: &Value) -> Option<Vec<Link>> {
    let Value::Compound(items) = value else {
        return None;
    };
    let (count, rest) = items.split_first()?;
    let Value::Int(count) = count else {
        return None;
    };
    let count = usize::try_from(*count).ok()?;
    if rest.len() != count * 8 {
        return None;
    }
    rest.chunks(8)
        .map(|link| {
            Some(Link {
                approached: link[0].as_str()?.to_string(),
                via: link[1].as_str()?.to_string(),
            })
        })
        .collect()
}

/// Our route of a SUMO route: the stop line where it first enters a junction, the exit
/// [`EXIT_MARGIN_M`] past the last, and the turn its junctions make.
pub fn route_of(name: String, geometry: &RouteGeometry) -> Result<Route, CosimError> {
    let distinct = geometry
        .points
        .windows(2)
        .any(|pair| pair[0].distance(pair[1]) > 1e-9);
    if !distinct {
        return Err(CosimError::Route {
            route: name,
            detail: "a route shorter than a point".into(),
        });
    }
    let path = Path::new(geometry.points.clone());
    let length = path.length_m();
    let (stop_line_s, exit_s, turn) = match (geometry.junctions.first(), geometry.junctions.last())
    {
        (Some(first), Some(last)) => {
            let turned = wrap_angle(path.heading_at(last.1 + 0.5) - path.heading_at(first.0 - 0.5));
            let turn = if turned > TURN_RAD {
                Turn::Left
            } else if turned < -TURN_RAD {
                Turn::Right
            } else {
                Turn::Straight
            };
            (first.0, (last.1 + EXIT_MARGIN_M).min(length), turn)
        }
        _ => (length, length, Turn::Straight),
    };
    Ok(Route {
        entry: name.clone(),
        name,
        turn,
        path,
        stop_line_s,
        exit_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn links_are_read_from_sumos_compound() {
        let link = |to: &str, via: &str| {
            vec![
                Value::Str(to.into()),
                Value::Str(via.into()),
                Value::UByte(0),
                Value::UByte(1),
                Value::UByte(0),
                Value::Str("m".into()),
                Value::Str("s".into()),
                Value::Double(14.4),
            ]
        };
        let mut items = vec![Value::Int(2)];
        items.extend(link("n_out_0", ":C_7_0"));
        items.extend(link("e_out_0", ":C_6_0"));
        let links = parse_links(&Value::Compound(items.clone())).unwrap_or_default();
        assert_eq!(links.len(), 2);
        assert_eq!(links[1].approached, "e_out_0");
        assert_eq!(links[0].via, ":C_7_0");
        items[0] = Value::Int(3);
        assert!(parse_links(&Value::Compound(items)).is_none());
    }

    #[test]
    fn a_route_turns_where_its_junctions_turn() {
        // In from the south, a quarter circle to the left through the junction, out west.
        let mut points = vec![Vec2::new(0.0, -50.0), Vec2::new(0.0, -5.0)];
        points.extend(world_model::geometry::ccw_arc(
            Vec2::new(-5.0, -5.0),
            5.0,
            0.0,
            90.0,
            5.0,
        ));
        points.push(Vec2::new(-50.0, 0.0));
        let geometry = RouteGeometry {
            points,
            junctions: vec![(45.0, 45.0 + 5.0 * std::f64::consts::FRAC_PI_2)],
        };
        let route = route_of("s-w".into(), &geometry).expect("a route");
        assert_eq!(route.turn, Turn::Left);
        assert!((route.stop_line_s - 45.0).abs() < 1e-9);
        assert!((route.exit_s - (45.0 + 7.854 + 5.0)).abs() < 0.01);
        let dot = RouteGeometry {
            points: vec![Vec2::new(1.0, 1.0); 3],
            junctions: vec![],
        };
        assert!(route_of("dot".into(), &dot).is_err());
    }
}
