//! Drawing the dashboard (ratatui): header with time and stage, the map of the fleet, and a
//! table per vehicle. Pure drawing from a [`Dashboard`]; testable with ratatui's `TestBackend`.
use super::state::Dashboard;
use ratatui::layout::{Constraint, Direction, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Line as CanvasLine, Points};
use ratatui::widgets::{Block, Borders, Gauge, Paragraph, Row, Table};
use ratatui::Frame;

const PALETTE: [Color; 6] = [
    Color::Cyan,
    Color::Yellow,
    Color::Green,
    Color::Magenta,
    Color::LightRed,
    Color::LightBlue,
];

fn vehicle_color(id: u32) -> Color {
    PALETTE[id as usize % PALETTE.len()]
}

/// Draws the whole dashboard into `frame`.
pub fn draw(frame: &mut Frame, d: &Dashboard) {
    let rows = Layout::default()
        .direction(Direction::Vertical)
        .constraints([
            // Room for the radio's line when the run has one.
            Constraint::Length(if d.link_counts.is_empty() { 4 } else { 5 }),
            Constraint::Length(1),
            Constraint::Min(5),
            Constraint::Length(1),
        ])
        .split(frame.area());
    frame.render_widget(header(d), rows[0]);
    frame.render_widget(progress(d), rows[1]);
    let body = Layout::default()
        .direction(Direction::Horizontal)
        .constraints([Constraint::Percentage(62), Constraint::Percentage(38)])
        .split(rows[2]);
    draw_map(frame, d, body[0]);
    frame.render_widget(vehicle_table(d), body[1]);
    let help = if d.finished {
        "run finished · q: quit"
    } else {
        "q: quit the view (the run goes on) · Ctrl-C: stop the run"
    };
    frame.render_widget(
        Paragraph::new(help).style(Style::default().fg(Color::DarkGray)),
        rows[3],
    );
}

fn header(d: &Dashboard) -> Paragraph<'static> {
    let speed = d
        .speed
        .map(|s| format!(" · {s}× real time"))
        .unwrap_or_default();
    let first = Line::from(vec![
        Span::styled(
            format!(" {} ", d.scenario),
            Style::default().add_modifier(Modifier::BOLD),
        ),
        Span::raw(format!("t = {:.1} s", d.t_s)),
        Span::raw(if d.total_s > 0.0 {
            format!(" / {:.0} s", d.total_s)
        } else {
            String::new()
        }),
        Span::raw(speed),
        Span::raw(" · stage "),
        Span::styled(
            d.stage.clone(),
            Style::default()
                .fg(Color::Yellow)
                .add_modifier(Modifier::BOLD),
        ),
        Span::raw(format!(" · {} vehicles", d.vehicles.len())),
    ]);
    let rates = if d.class_rates.is_empty() && d.finished {
        " messages per simulated second: - (the run is over; see summary.json)".to_string()
    } else if d.class_rates.is_empty() {
        " messages per simulated second: waiting for snapshots".to_string()
    } else {
        let parts: Vec<String> = d
            .class_rates
            .iter()
            .map(|(c, r)| format!("{c} {r:.2}"))
            .collect();
        format!(" messages per simulated second: {}", parts.join(", "))
    };
    let mut lines = vec![first, Line::from(rates)];
    if !d.link_counts.is_empty() {
        lines.push(Line::from(radio_line(d)));
    }
    Paragraph::new(lines).block(
        Block::default()
            .borders(Borders::BOTTOM)
            .title(" uavbs live "),
    )
}

/// What the radio did so far, per kind of link (shown only when the run has one).
pub fn radio_line(d: &Dashboard) -> String {
    let parts: Vec<String> = d
        .link_counts
        .iter()
        .map(|(kind, c)| {
            format!(
                "{kind} {} offered / {} delivered / {} lost / {} dropped",
                c.offered, c.delivered, c.lost, c.queue_dropped
            )
        })
        .collect();
    format!(" radio: {}", parts.join(" · "))
}

fn progress(d: &Dashboard) -> Gauge<'static> {
    Gauge::default()
        .gauge_style(Style::default().fg(if d.finished {
            Color::Green
        } else {
            Color::Blue
        }))
        .ratio(d.fraction())
        .label(format!("{:.0} %", d.fraction() * 100.0))
}

/// Map bounds around everything drawn, widened so that a metre is as long across as up in a
/// terminal whose cells are about twice as high as wide.
pub fn map_bounds(d: &Dashboard, area: Rect) -> ([f64; 2], [f64; 2]) {
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for r in d.vehicles.values() {
        xs.extend([r.x_m, r.vp_x_m]);
        ys.extend([r.y_m, r.vp_y_m]);
    }
    for p in &d.group_path {
        xs.push(p[0]);
        ys.push(p[1]);
    }
    let span = |v: &[f64]| {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if lo.is_finite() {
            (lo, hi)
        } else {
            (-500.0, 500.0)
        }
    };
    let ((x0, x1), (y0, y1)) = (span(&xs), span(&ys));
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let cols = area.width.saturating_sub(2).max(1) as f64;
    let rows = area.height.saturating_sub(2).max(1) as f64 * 2.0;
    // Metres per cell column, the same up and across, with a 10 % margin.
    let scale = ((x1 - x0).max(200.0) / cols).max((y1 - y0).max(200.0) / rows) * 1.1;
    let (hw, hh) = (scale * cols / 2.0, scale * rows / 2.0);
    ([cx - hw, cx + hw], [cy - hh, cy + hh])
}

fn draw_map(frame: &mut Frame, d: &Dashboard, area: Rect) {
    let (x_bounds, y_bounds) = map_bounds(d, area);
    let canvas = Canvas::default()
        .block(
            Block::default()
                .borders(Borders::ALL)
                .title(" map (m) · vehicles: id, virtual points: + "),
        )
        .marker(Marker::Braille)
        .x_bounds(x_bounds)
        .y_bounds(y_bounds)
        .paint(|ctx| {
            for w in d.group_path.windows(2) {
                ctx.draw(&CanvasLine {
                    x1: w[0][0],
                    y1: w[0][1],
                    x2: w[1][0],
                    y2: w[1][1],
                    color: Color::DarkGray,
                });
            }
            for (id, trail) in &d.trails {
                let coords: Vec<(f64, f64)> = trail.iter().copied().collect();
                ctx.draw(&Points {
                    coords: &coords,
                    color: vehicle_color(*id),
                });
            }
            ctx.layer();
            for (id, r) in &d.vehicles {
                ctx.print(
                    r.vp_x_m,
                    r.vp_y_m,
                    Span::styled("+", Style::default().fg(Color::White)),
                );
                let style = match r.status.as_str() {
                    "ok" => Style::default()
                        .fg(vehicle_color(*id))
                        .add_modifier(Modifier::BOLD),
                    _ => Style::default().fg(Color::Red).add_modifier(Modifier::BOLD),
                };
                ctx.print(r.x_m, r.y_m, Span::styled(format!("{id}"), style));
            }
        });
    frame.render_widget(canvas, area);
}

fn vehicle_table(d: &Dashboard) -> Table<'static> {
    let rows: Vec<Row> = d
        .vehicles
        .iter()
        .map(|(id, r)| {
            let rate = d
                .vehicle_rate(*id)
                .map_or("-".to_string(), |x| format!("{x:.1}"));
            let status_style = match r.status.as_str() {
                "ok" => Style::default(),
                _ => Style::default().fg(Color::Red),
            };
            Row::new(vec![
                Span::styled(format!("v{id}"), Style::default().fg(vehicle_color(*id))),
                Span::raw(r.stage.clone()),
                Span::raw(format!("{:.2}", r.tracking_error_m)),
                Span::raw(rate),
                Span::styled(r.status.clone(), status_style),
            ])
        })
        .collect();
    Table::new(
        rows,
        [
            Constraint::Length(5),
            Constraint::Length(11),
            Constraint::Length(9),
            Constraint::Length(7),
            Constraint::Length(8),
        ],
    )
    .header(
        Row::new(vec!["id", "stage", "error m", "msg/s", "status"])
            .style(Style::default().add_modifier(Modifier::BOLD)),
    )
    .block(Block::default().borders(Borders::ALL).title(" vehicles "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::tail::LiveRow;
    use ratatui::backend::TestBackend;
    use ratatui::Terminal;

    fn dashboard() -> Dashboard {
        let mut d = Dashboard::default();
        d.scenario = "paper hexagon".into();
        d.total_s = 100.0;
        let rows: Vec<LiveRow> = (0..6)
            .map(|v| LiveRow {
                t_s: 25.0,
                vehicle: v,
                stage: if v == 5 {
                    "serve_a".into()
                } else {
                    "transfer".into()
                },
                x_m: 300.0 * v as f64,
                y_m: 150.0 * (v % 2) as f64,
                vp_x_m: 300.0 * v as f64 + 20.0,
                vp_y_m: 0.0,
                tracking_error_m: 1.25 * v as f64,
                status: if v == 3 {
                    "failsafe".into()
                } else {
                    "ok".into()
                },
            })
            .collect();
        d.update(&rows, &Default::default());
        d
    }

    fn text(backend: &TestBackend) -> String {
        let buffer = backend.buffer();
        let width = buffer.area.width as usize;
        buffer
            .content
            .chunks(width)
            .map(|line| line.iter().map(|c| c.symbol()).collect::<String>())
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn the_rendered_screen_names_the_stage_and_every_vehicle() {
        let d = dashboard();
        let mut terminal = Terminal::new(TestBackend::new(120, 40)).unwrap();
        terminal.draw(|f| draw(f, &d)).unwrap();
        let screen = text(terminal.backend());
        assert!(screen.contains("paper hexagon"), "{screen}");
        assert!(screen.contains("stage transfer"), "{screen}");
        assert!(screen.contains("t = 25.0 s / 100 s"), "{screen}");
        assert!(screen.contains("25 %"), "{screen}");
        assert!(
            screen.contains("messages per simulated second: waiting"),
            "{screen}"
        );
        for v in 0..6 {
            assert!(
                screen.contains(&format!("v{v} ")),
                "vehicle {v} in the table:\n{screen}"
            );
        }
        assert!(screen.contains("failsafe"));
        assert!(screen.contains("6.25"), "error of vehicle 5");
    }

    #[test]
    fn the_map_keeps_every_vehicle_inside_with_equal_scales() {
        let d = dashboard();
        let area = Rect::new(0, 0, 74, 36);
        let (x, y) = map_bounds(&d, area);
        for r in d.vehicles.values() {
            assert!(x[0] < r.x_m && r.x_m < x[1] && y[0] < r.y_m && r.y_m < y[1]);
        }
        let per_col = (x[1] - x[0]) / 72.0;
        let per_half_row = (y[1] - y[0]) / 68.0;
        assert!((per_col - per_half_row).abs() < 1e-9 * per_col);
    }
}
