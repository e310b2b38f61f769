//! Drawing a [`VehicleView`] into a ratatui frame: the scenario from above, what the Reasoner
//! thinks of each human, what the Actor did and from which memory, what the eHMI shows,
//! latency sparklines and the health of each service, each with the age of what it shows.

use crate::state::{Latency, Received, Staleness, VehicleView};
use ipc_schema::mirror::{SceneFrameJson, VehicleStateJson};
use ipc_schema::{ActuationStatus, DrivingStyle, ScenarioKind};
use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Circle, Context, Line as CanvasLine};
use ratatui::widgets::{Block, Paragraph, Sparkline, Wrap};
use std::time::{Duration, Instant};
use world_model::scenario::Scenario;

/// The colour of a human by the style the Reasoner inferred (grey: nothing said yet).
pub fn style_colour(style: Option<DrivingStyle>) -> Color {
    match style {
        Some(DrivingStyle::Aggressive) => Color::Red,
        Some(DrivingStyle::General) => Color::Yellow,
        Some(DrivingStyle::Conservative) => Color::Green,
        None => Color::Gray,
    }
}

fn age_text(age: Duration) -> String {
    if age < Duration::from_secs(1) {
        format!("{} ms", age.as_millis())
    } else {
        format!("{:.1} s", age.as_secs_f64())
    }
}

/// "12 ms ago" in the normal colour, or "STALE 3.2 s" in red.
fn age_span<T>(message: &Received<T>, limit: Duration, now: Instant) -> Span<'static> {
    let age = message.age(now);
    if age > limit {
        Span::styled(
            format!("STALE {}", age_text(age)),
            Style::default().fg(Color::Red).add_modifier(Modifier::BOLD),
        )
    } else {
        Span::styled(
            format!("{} ago", age_text(age)),
            Style::default().fg(Color::DarkGray),
        )
    }
}

fn micros(us: u64) -> String {
    if us >= 10_000 {
        format!("{:.1} ms", us as f64 / 1_000.0)
    } else {
        format!("{us} µs")
    }
}

/// Draws the whole screen. `source` says where the data comes from (for the title).
pub fn draw(
    frame: &mut Frame,
    view: &VehicleView,
    staleness: &Staleness,
    source: &str,
    now: Instant,
) {
    let [top, body, bottom] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Min(12),
        Constraint::Length(7),
    ])
    .areas(frame.area());
    frame.render_widget(
        Paragraph::new(title_line(view, staleness, source, now)),
        top,
    );
    let [map, side] =
        Layout::horizontal([Constraint::Percentage(55), Constraint::Percentage(45)]).areas(body);
    draw_map(frame, map, view, now, staleness);
    let [reasoner, actor, actuation, health] = Layout::vertical([
        Constraint::Length(8),
        Constraint::Length(5),
        Constraint::Length(5),
        Constraint::Min(4),
    ])
    .areas(side);
    frame.render_widget(reasoner_panel(view, now), reasoner);
    frame.render_widget(actor_panel(view, staleness, now), actor);
    frame.render_widget(actuation_panel(view, staleness, now), actuation);
    frame.render_widget(health_panel(view, now), health);
    draw_latencies(frame, bottom, view);
}

fn title_line(
    view: &VehicleView,
    staleness: &Staleness,
    source: &str,
    now: Instant,
) -> Line<'static> {
    let mut spans = vec![Span::styled(
        format!(
            " actor-reasoner monitor · vehicle {} · {source} ",
            view.vehicle
        ),
        Style::default().add_modifier(Modifier::BOLD),
    )];
    match view.silent_for(now) {
        None => spans.push(Span::styled(
            " waiting for the first message ",
            Style::default().fg(Color::Black).bg(Color::Yellow),
        )),
        Some(silence) if silence > staleness.stream_after => spans.push(Span::styled(
            format!(
                " NO DATA for {} · vehicle or link down · showing the last known state ",
                age_text(silence)
            ),
            Style::default()
                .fg(Color::White)
                .bg(Color::Red)
                .add_modifier(Modifier::BOLD),
        )),
        Some(_) => spans.push(Span::styled(
            " live ",
            Style::default().fg(Color::Black).bg(Color::Green),
        )),
    }
    spans.push(Span::raw("  q quits"));
    Line::from(spans)
}

/// World bounds around the junction, wide enough for every vehicle in `positions` (but no
/// wider than the map), keeping the aspect ratio in a terminal area whose cells are about
/// twice as tall as wide.
fn bounds_for(kind: ScenarioKind, area: Rect, positions: &[(f64, f64)]) -> ([f64; 2], [f64; 2]) {
    let scenario = world_model::scenario::Scenario::get(kind);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for route in &scenario.routes {
        for p in route.path.points() {
            x0 = x0.min(p.x);
            x1 = x1.max(p.x);
            y0 = y0.min(p.y);
            y1 = y1.max(p.y);
        }
    }
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let map_half = ((x1 - x0).max(y1 - y0) / 2.0).max(1.0);
    let needed = positions
        .iter()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| (x - cx).abs().max((y - cy).abs()))
        .fold(0.0_f64, f64::max);
    let half = (needed + 12.0).clamp(30.0, map_half);
    let cols = f64::from(area.width.saturating_sub(2).max(1));
    let rows = f64::from(area.height.saturating_sub(2).max(1));
    let metres_per_col = (2.0 * half / cols).max(half / rows);
    (
        [
            cx - metres_per_col * cols / 2.0,
            cx + metres_per_col * cols / 2.0,
        ],
        [cy - metres_per_col * rows, cy + metres_per_col * rows],
    )
}

/// A vehicle as a thick stroke from its rear to its front.
fn vehicle_strokes(v: &VehicleStateJson, colour: Color) -> Vec<CanvasLine> {
    let (dx, dy) = (v.heading_rad.cos(), v.heading_rad.sin());
    let half = v.length_m.max(1.0) / 2.0;
    let (nx, ny) = (-dy * v.width_m / 4.0, dx * v.width_m / 4.0);
    [-1.0, 0.0, 1.0]
        .iter()
        .map(|k| CanvasLine {
            x1: v.position_x_m - dx * half + nx * k,
            y1: v.position_y_m - dy * half + ny * k,
            x2: v.position_x_m + dx * half + nx * k,
            y2: v.position_y_m + dy * half + ny * k,
            color: colour,
        })
        .collect()
}

/// The map's title: scenario, scene sequence number and the scene's age (red when stale).
fn map_title(
    scene: &Received<SceneFrameJson>,
    staleness: &Staleness,
    now: Instant,
) -> Line<'static> {
    let message = &scene.message;
    let mut title = vec![Span::raw(format!(
        " {} · scene #{} · ",
        message.scenario, message.header.sequence
    ))];
    title.push(age_span(scene, staleness.stream_after, now));
    title.push(Span::raw(" "));
    Line::from(title)
}

/// Paints the scene onto the map canvas: the scenario's lanes, then the opponent's conflict
/// point and the vehicles' outlines, then their labels (`others`: state, colour, whether it
/// is the opponent).
fn paint_scene(
    ctx: &mut Context,
    scenario: &Scenario,
    conflict: Option<(f64, f64)>,
    ego: &VehicleStateJson,
    others: &[(VehicleStateJson, Color, bool)],
) {
    for route in &scenario.routes {
        for w in route.path.points().windows(2) {
            ctx.draw(&CanvasLine {
                x1: w[0].x,
                y1: w[0].y,
                x2: w[1].x,
                y2: w[1].y,
                color: Color::DarkGray,
            });
        }
    }
    ctx.layer();
    if let Some((x, y)) = conflict {
        ctx.draw(&Circle {
            x,
            y,
            radius: 1.5,
            color: Color::Magenta,
        });
    }
    for stroke in vehicle_strokes(ego, Color::Cyan) {
        ctx.draw(&stroke);
    }
    for (v, colour, _) in others {
        for stroke in vehicle_strokes(v, *colour) {
            ctx.draw(&stroke);
        }
    }
    ctx.layer();
    ctx.print(
        ego.position_x_m + 3.0,
        ego.position_y_m + 3.0,
        Line::styled(format!("AV {:.1} m/s", ego.speed_mps), Color::Cyan),
    );
    for (v, colour, is_opponent) in others {
        let mark = if *is_opponent { "◆ " } else { "" };
        ctx.print(
            v.position_x_m + 3.0,
            v.position_y_m + 3.0,
            Line::styled(
                format!("{mark}HV {} {:.1} m/s", v.vehicle_id, v.speed_mps),
                *colour,
            ),
        );
    }
}

fn draw_map(
    frame: &mut Frame,
    area: Rect,
    view: &VehicleView,
    now: Instant,
    staleness: &Staleness,
) {
    let Some(scene) = &view.scene else {
        frame.render_widget(
            Paragraph::new("no scene yet").block(Block::bordered().title(" scene ")),
            area,
        );
        return;
    };
    let message = &scene.message;
    let title = map_title(scene, staleness, now);
    let positions: Vec<(f64, f64)> = std::iter::once(&message.ego)
        .chain(message.others.iter().map(|o| &o.vehicle))
        .map(|v| (v.position_x_m, v.position_y_m))
        .collect();
    let (x_bounds, y_bounds) = bounds_for(message.scenario, area, &positions);
    let scenario = Scenario::get(message.scenario);
    let opponent = view.opponent_id();
    let ego = message.ego.clone();
    let others: Vec<(VehicleStateJson, Color, bool)> = message
        .others
        .iter()
        .map(|o| {
            let id = o.vehicle.vehicle_id;
            (
                o.vehicle.clone(),
                style_colour(view.style_of(id)),
                opponent == Some(id),
            )
        })
        .collect();
    let conflict = message
        .others
        .iter()
        .find(|o| Some(o.vehicle.vehicle_id) == opponent)
        .map(|o| (o.conflict.conflict_x_m, o.conflict.conflict_y_m));
    let canvas = Canvas::default()
        .block(Block::bordered().title(title))
        .marker(Marker::Braille)
        .x_bounds(x_bounds)
        .y_bounds(y_bounds)
        .paint(move |ctx| paint_scene(ctx, &scenario, conflict, &ego, &others));
    frame.render_widget(canvas, area);
}

fn label(text: &str) -> Span<'static> {
    Span::styled(format!("{text} "), Style::default().fg(Color::DarkGray))
}

fn reasoner_panel(view: &VehicleView, now: Instant) -> Paragraph<'static> {
    let block = Block::bordered().title(" Reasoner ");
    if view.verdicts.is_empty() {
        return Paragraph::new("no verdict yet").block(block);
    }
    let opponent = view.opponent_id();
    // The opponent's verdict first, then the newest about anyone else.
    let mut verdicts: Vec<_> = view.verdicts.values().collect();
    verdicts.sort_by_key(|v| {
        (
            Some(v.message.hv_vehicle_id) != opponent,
            std::cmp::Reverse(v.at),
        )
    });
    let mut lines = Vec::new();
    for verdict in verdicts.iter().take(2) {
        let m = &verdict.message;
        let style = Style::default().fg(style_colour(Some(m.style)));
        let mut head = vec![Span::styled(
            format!("HV {}", m.hv_vehicle_id),
            style.add_modifier(Modifier::BOLD),
        )];
        if Some(m.hv_vehicle_id) == opponent {
            head.push(Span::raw(" ◆ opponent"));
        }
        head.push(Span::raw("  "));
        // Verdicts come when the Reasoner is free: their age is information, not staleness.
        // Aged on the vehicle's clock: the bridge may hand a late joiner an old one.
        let age = view
            .vehicle_age(m.header.stamp_ns, now)
            .unwrap_or_else(|| verdict.age(now));
        head.push(Span::styled(
            format!("{} ago", age_text(age)),
            Style::default().fg(Color::DarkGray),
        ));
        lines.push(Line::from(head));
        lines.push(Line::from(vec![
            label("intent"),
            Span::raw(format!("{}  ", m.intent)),
            label("style"),
            Span::styled(m.style.to_string(), style),
            Span::raw("  "),
            label("action"),
            Span::raw(m.av_action.to_string()),
        ]));
        let mut detail = vec![
            label("eHMI"),
            Span::raw(format!("\"{}\"  ", m.ehmi.text)),
            label("took"),
            Span::raw(micros(m.latency.total_ns / 1_000)),
        ];
        if m.is_fallback {
            detail.push(Span::styled("  FALLBACK", Style::default().fg(Color::Red)));
        }
        lines.push(Line::from(detail));
    }
    if let Some(instruction) = &view.instruction {
        lines.push(Line::from(vec![
            label("heard"),
            Span::raw(format!(
                "HV {}: \"{}\" ",
                instruction.message.vehicle_id, instruction.message.text.text
            )),
            Span::styled(
                format!(
                    "{} ago",
                    age_text(
                        view.vehicle_age(instruction.message.header.stamp_ns, now)
                            .unwrap_or_else(|| instruction.age(now))
                    )
                ),
                Style::default().fg(Color::DarkGray),
            ),
        ]));
    }
    Paragraph::new(lines).block(block).wrap(Wrap { trim: true })
}

fn actor_panel(view: &VehicleView, staleness: &Staleness, now: Instant) -> Paragraph<'static> {
    let mut title = vec![Span::raw(" Actor ")];
    let Some(command) = &view.command else {
        return Paragraph::new("no command yet").block(Block::bordered().title(title));
    };
    title.push(age_span(command, staleness.stream_after, now));
    title.push(Span::raw(" "));
    let m = &command.message;
    let memory = match m.memory_record_id {
        Some(id) => format!("memory #{id}"),
        None => "no memory (rule)".to_string(),
    };
    let mut lines = vec![
        Line::from(vec![
            label("action"),
            Span::styled(
                m.meta_action.to_string(),
                Style::default().add_modifier(Modifier::BOLD),
            ),
            Span::raw(format!("  {:+.1} m/s²  ", m.acceleration_mps2)),
            label("block"),
            Span::styled(
                m.style_block.to_string(),
                Style::default().fg(style_colour(Some(m.style_block))),
            ),
        ]),
        Line::from(vec![
            Span::raw(format!("{memory}  ")),
            label("retrieval"),
            Span::raw(micros(m.retrieval_time_ns / 1_000)),
            Span::raw(format!("  scene #{}", m.scene_sequence)),
        ]),
    ];
    if m.is_fallback {
        lines.push(Line::styled(
            "fallback: no record near this scene",
            Style::default().fg(Color::Yellow),
        ));
    }
    Paragraph::new(lines).block(Block::bordered().title(Line::from(title)))
}

fn actuation_panel(view: &VehicleView, staleness: &Staleness, now: Instant) -> Paragraph<'static> {
    let mut title = vec![Span::raw(" Actuation · eHMI ")];
    let Some(actuation) = &view.actuation else {
        return Paragraph::new("no actuation state yet").block(Block::bordered().title(title));
    };
    title.push(age_span(actuation, staleness.stream_after, now));
    title.push(Span::raw(" "));
    let m = &actuation.message;
    let status_style = match m.status {
        ActuationStatus::Nominal => Style::default().fg(Color::Green),
        _ => Style::default().fg(Color::Red).add_modifier(Modifier::BOLD),
    };
    let lines = vec![
        Line::from(vec![
            label("status"),
            Span::styled(m.status.to_string(), status_style),
            Span::raw(format!(
                "  {:+.1} m/s²  throttle {:.0}%  brake {:.0}%",
                m.applied_acceleration_mps2,
                m.throttle_fraction * 100.0,
                m.brake_fraction * 100.0
            )),
        ]),
        Line::from(vec![
            label("display shows"),
            Span::styled(
                format!("\"{}\"", m.ehmi.text),
                Style::default()
                    .fg(Color::White)
                    .add_modifier(Modifier::BOLD),
            ),
        ]),
    ];
    Paragraph::new(lines).block(Block::bordered().title(Line::from(title)))
}

/// The service behind each topic, as the bridge sees it on the vehicle.
fn service_of(topic: &str) -> &str {
    match ipc_schema::TopicId::from_key(topic) {
        // Instructions come from the humans over V2V (perception only passes them on).
        Some(ipc_schema::TopicId::Instruction) => "V2V words",
        Some(t) => t.producer(),
        None => topic,
    }
}

fn health_panel(view: &VehicleView, now: Instant) -> Paragraph<'static> {
    let mut title = vec![Span::raw(" Health (as the bridge sees it) ")];
    let Some(health) = &view.health else {
        return Paragraph::new("no heartbeat from the bridge yet")
            .block(Block::bordered().title(title));
    };
    // The heartbeat comes every second: three missed ones mean the bridge is gone.
    title.push(age_span(health, Duration::from_secs(3), now));
    title.push(Span::raw(" "));
    let m = &health.message;
    let mut lines = vec![Line::from(format!(
        "bridge up {:.0} s · remote instructions {} in, {} refused",
        m.uptime_s, m.remote_instructions_accepted, m.remote_instructions_refused
    ))];
    if m.actuation_lost {
        lines.push(Line::styled(
            "ACTUATION LOST: no heartbeat from the controller (the vehicle brakes on its own)",
            Style::default().fg(Color::Red),
        ));
    }
    for topic in &m.topics {
        let (text, colour) = match topic.last_received_ago_ms {
            None => ("never".to_string(), Color::DarkGray),
            Some(ms) if ms <= 1_000 => (format!("{ms} ms ago"), Color::Green),
            Some(ms) if ms <= 5_000 => {
                (age_text(Duration::from_millis(ms)) + " ago", Color::Yellow)
            }
            Some(ms) => (age_text(Duration::from_millis(ms)) + " ago", Color::Red),
        };
        lines.push(Line::from(vec![
            Span::styled(
                format!("{:<11}", service_of(&topic.topic)),
                Style::default().fg(colour),
            ),
            Span::raw(format!(
                "{:<10} {text:<12} {} read, {} sent",
                topic.topic, topic.received, topic.sent
            )),
        ]));
    }
    if view.refused > 0 {
        lines.push(Line::styled(
            format!(
                "{} messages refused; newest: {}",
                view.refused,
                view.last_refusal.as_deref().unwrap_or("")
            ),
            Style::default().fg(Color::Yellow),
        ));
    }
    Paragraph::new(lines).block(Block::bordered().title(Line::from(title)))
}

fn draw_latencies(frame: &mut Frame, area: Rect, view: &VehicleView) {
    let block = Block::bordered().title(" Latency per hop (vehicle clock; newest right) ");
    let inner = block.inner(area);
    frame.render_widget(block, area);
    let rows = Layout::vertical([Constraint::Length(1); 5]).split(inner);
    for (latency, row) in Latency::ALL.iter().zip(rows.iter()) {
        let [name, spark] =
            Layout::horizontal([Constraint::Length(40), Constraint::Min(10)]).areas(*row);
        let history = view.latencies.get(latency);
        let summary = match history.and_then(|h| Some((h.latest_us()?, h.p50_us()?))) {
            Some((latest, p50)) => format!(
                "{:<19} {:>9} p50 {:>9}",
                latency.label(),
                micros(latest),
                micros(p50)
            ),
            None => format!("{:<19} no data", latency.label()),
        };
        frame.render_widget(Paragraph::new(summary), name);
        if let Some(history) = history {
            // Only the newest samples that fit.
            let samples = history.samples_us();
            let fit = usize::from(spark.width).min(samples.len());
            frame.render_widget(
                Sparkline::default()
                    .data(&samples[samples.len() - fit..])
                    .style(Style::default().fg(Color::Cyan)),
                spark,
            );
        }
    }
}

/// The screen as text, `width` × `height` cells: for logs, scripts and tests, and for a
/// terminal-less `monitor --snapshot-after`.
pub fn snapshot_text(
    view: &VehicleView,
    staleness: &Staleness,
    source: &str,
    now: Instant,
    width: u16,
    height: u16,
) -> Result<String, std::io::Error> {
    let mut terminal = ratatui::Terminal::new(ratatui::backend::TestBackend::new(width, height))
        .map_err(|e| std::io::Error::other(e.to_string()))?;
    terminal
        .draw(|frame| draw(frame, view, staleness, source, now))
        .map_err(|e| std::io::Error::other(e.to_string()))?;
    let buffer = terminal.backend().buffer();
    let mut text = String::new();
    for y in 0..buffer.area.height {
        let line: String = (0..buffer.area.width)
            .map(|x| buffer[(x, y)].symbol())
            .collect();
        text.push_str(line.trim_end());
        text.push('\n');
    }
    Ok(text)
}
