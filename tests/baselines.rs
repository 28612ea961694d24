//! Issue 23: the baselines answer a loss as their literature does, with no help from the
//! loose-coupling coordinator, and every strategy is measured over the same window.
use std::convert::Infallible;
use uavbs::core::config::{self, Config, PAPER_HEXAGON_TOML};
use uavbs::core::mission::{MissionPlan, PlanKind, VpLaw};
use uavbs::engine::inproc_faults::FaultyInProcessLink;
use uavbs::experiments::compare::{kill_event_toml, loss_events};
use uavbs::fleet::run::{run_inprocess, run_inprocess_with_faults};
use uavbs::output::summary::Summary;
use uavbs::roles::lockstep::{run_lockstep, TickSink};
use uavbs::roles::messages::{PeerStateMsg, VirtualPointMsg};
use uavbs::roles::setup::Fleet;
use uavbs::roles::telemetry::TelemetryRow;
use uavbs::roles::vehicle::{elect_leader, ring_replacement};

fn config_with(kill: Option<(u32, f64)>, overrides: &[&str]) -> Config {
    let text = match kill {
        Some((vehicle, t_s)) => format!("{PAPER_HEXAGON_TOML}{}", kill_event_toml(vehicle, t_s)),
        None => PAPER_HEXAGON_TOML.to_string(),
    };
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    config::parse_with_overrides("paper", &text, &overrides)
        .unwrap()
        .config
}

/// The loss `uavbs compare` flies midway through the transfer.
fn midway(config: &Config) -> f64 {
    let events = loss_events(config, None).unwrap();
    let transfer = events.iter().find(|e| e.phase == "transfer").unwrap();
    transfer.t_s
}

fn fly_with_faults(config: &Config) -> Summary {
    let dir = tempfile::tempdir().unwrap();
    run_inprocess_with_faults(config, dir.path()).unwrap()
}

struct Discard;
impl TickSink for Discard {
    type Error = Infallible;
    fn on_tick(&mut self, _rows: &[TelemetryRow]) -> Result<(), Infallible> {
        Ok(())
    }
}

#[test]
fn the_loss_midway_is_inside_the_transfer() {
    let config = config_with(None, &[]);
    let plan = MissionPlan::from_config(&config).unwrap();
    let PlanKind::Formation(f) = &plan.kind else {
        panic!()
    };
    let start = f.transfer_tick as f64 * plan.dt_s;
    let t = midway(&config);
    assert!((t - (start + 0.5 * f.transfer_duration_s())).abs() <= plan.dt_s);
    assert_eq!(t, 713.0, "600 s + 227 s / 2, on a control step");
    let moved = loss_events(&config, Some(650.0)).unwrap();
    assert_eq!(moved[1].t_s, 650.0, "--loss-at moves the second loss");
    assert_eq!(moved[0].t_s, 330.0, "the first stays in serve");
}

#[test]
fn a_leader_lost_mid_transfer_without_election_leaves_followers_without_any_coordinator_law() {
    let base = config_with(None, &["strategy.kind=leader_follower"]);
    let t_kill = midway(&base);
    let config = config_with(
        Some((0, t_kill)),
        &[
            "strategy.kind=leader_follower",
            "strategy.on_leader_loss=hold",
        ],
    );
    // Exact message count: 18 laws (start, assignment, transfer for six), the leader's state to
    // its five followers at every step it flew (ticks 0..t_kill), and nothing else: no law
    // after the loss.
    let s = fly_with_faults(&config);
    let steps = (t_kill / s.dt_s) as u64;
    let coordination = &s.messages["coordination"];
    assert_eq!(coordination.count, 18 + 5 * steps);
    assert_eq!(
        coordination.bytes,
        18 * std::mem::size_of::<VirtualPointMsg>() as u64
            + 5 * steps * std::mem::size_of::<PeerStateMsg>() as u64
    );
    assert_eq!(s.assignments.len(), 1, "no re-assignment after the loss");
    // Every follower said so itself, after the peer timeout (3 s at 1 s steps: the fourth
    // silent step).
    let holds: Vec<_> = s.peer_losses.iter().filter(|r| r.peer == 0).collect();
    assert_eq!(holds.len(), 5);
    for r in &holds {
        assert_eq!(r.response, "hold");
        assert_eq!(r.last_heard_s, Some(t_kill - 1.0));
        assert_eq!(r.detected_s, t_kill + 3.0);
        assert!(r.new_peer.is_none());
    }
    // The laws the followers hold at the end are the ones the mission timeline gave them at the
    // transfer's start: nothing reached them afterwards.
    let fleet = Fleet::build(&config).unwrap();
    let plan = fleet.plan.clone();
    let PlanKind::Formation(f) = &plan.kind else {
        panic!()
    };
    let transfer_s = f.transfer_tick as f64 * plan.dt_s;
    let (mut link, mut plant) = FaultyInProcessLink::new(&config, fleet);
    run_lockstep(&mut plant, &mut link, &mut Discard, plan.ticks, |_| true).unwrap();
    for v in 1..6 {
        match link.vehicles()[v].law() {
            Some(VpLaw::Track {
                t_start_s,
                s_start_m,
                offset,
                ..
            }) => {
                assert_eq!(*t_start_s, transfer_s, "vehicle {v}");
                assert_eq!(*s_start_m, 0.0, "vehicle {v}");
                assert!(
                    f.slot_offsets.contains(offset),
                    "vehicle {v} keeps a hexagon slot, {offset:?}"
                );
            }
            other => panic!("vehicle {v} flies {other:?}"),
        }
        assert_eq!(
            link.vehicles()[v].leader(),
            Some(0),
            "hold keeps the leader"
        );
    }
}

#[test]
fn an_election_names_the_lowest_live_id_and_reports_how_long_it_took() {
    // The leader is vehicle 2: the rule names vehicle 0, not the next id.
    let overrides = [
        "strategy.kind=leader_follower",
        "strategy.on_leader_loss=elect",
        "strategy.leader=2",
    ];
    let t_kill = midway(&config_with(None, &overrides));
    let s = fly_with_faults(&config_with(Some((2, t_kill)), &overrides));
    assert_eq!(elect_leader(6, &[2]), Some(0));
    let records: Vec<_> = s.peer_losses.iter().filter(|r| r.peer == 2).collect();
    assert_eq!(records.len(), 5, "every survivor decided: {records:?}");
    for r in &records {
        assert_eq!(r.response, "elect");
        assert!(r.was_leader);
        assert_eq!(r.new_peer, Some(0), "{r:?}");
        assert_eq!(r.last_heard_s, Some(t_kill - 1.0));
        assert_eq!(r.detected_s, t_kill + 3.0);
        let heard = r.new_peer_heard_s.expect("the new leader is heard");
        if r.vehicle == 0 {
            assert_eq!(heard, r.detected_s, "the new leader takes office at once");
        } else {
            // It broadcasts from the step it takes office; followers use it one step later.
            assert_eq!(heard, r.detected_s + 1.0, "{r:?}");
        }
    }
    // No coordinator law after the loss: only the 18 mission laws and the peer states.
    assert_eq!(s.assignments.len(), 1);
    let json = serde_json::to_value(&s).unwrap();
    assert_eq!(json["peer_losses"].as_array().unwrap().len(), 5);
    // The new leader flies the group path: the survivors' formation holds after the loss.
    let after = s
        .formation
        .stage(uavbs::core::mission::Stage::Transfer)
        .unwrap();
    assert!(after.max_position_error_m.unwrap() < 100.0, "{after:?}");
}

#[test]
fn a_ring_closes_over_the_gap_and_a_complete_graph_drops_the_dead() {
    let ring = ["strategy.kind=consensus", "strategy.graph=ring"];
    let t_kill = midway(&config_with(None, &ring));
    let s = fly_with_faults(&config_with(Some((0, t_kill)), &ring));
    let mut closed: Vec<(u32, Option<u32>)> = s
        .peer_losses
        .iter()
        .map(|r| {
            assert_eq!(r.peer, 0);
            assert_eq!(r.response, "ring");
            assert!(r.new_peer_heard_s.is_some(), "{r:?}");
            (r.vehicle, r.new_peer)
        })
        .collect();
    closed.sort();
    assert_eq!(closed, vec![(1, Some(5)), (5, Some(1))]);
    let complete = ["strategy.kind=consensus", "strategy.graph=complete"];
    let s = fly_with_faults(&config_with(Some((0, t_kill)), &complete));
    assert_eq!(s.peer_losses.len(), 5);
    assert!(s
        .peer_losses
        .iter()
        .all(|r| r.response == "drop" && r.new_peer.is_none()));
    assert_eq!(
        s.assignments.len(),
        1,
        "the coordinator does not re-form consensus"
    );
}

#[test]
fn ring_replacement_walks_past_the_silent_and_stops_at_itself() {
    // Vehicle 1 loses its left neighbour 0: the ring closes to 5.
    assert_eq!(ring_replacement(1, 0, -1, 6, &[0]), Some(5));
    // ... and then 5 as well: to 4.
    assert_eq!(ring_replacement(1, 5, -1, 6, &[0, 5]), Some(4));
    // Right side: vehicle 5 loses 0, closes to 1.
    assert_eq!(ring_replacement(5, 0, 1, 6, &[0]), Some(1));
    // Everyone else gone: nobody to link to.
    assert_eq!(ring_replacement(1, 0, -1, 3, &[0, 2]), None);
    assert_eq!(elect_leader(4, &[0, 1, 2, 3]), None);
    assert_eq!(elect_leader(4, &[0, 1]), Some(2));
}

#[test]
fn every_strategy_is_measured_over_the_moving_structure_with_equal_counts() {
    let mut counts = Vec::new();
    for overrides in [
        &["strategy.kind=loose_coupling"][..],
        &["strategy.kind=leader_follower"],
        &["strategy.kind=consensus", "strategy.graph=ring"],
        &["strategy.kind=consensus", "strategy.graph=complete"],
        &["strategy.kind=tight_virtual_structure"],
    ] {
        let config = config_with(None, overrides);
        let dir = tempfile::tempdir().unwrap();
        let s = run_inprocess(&config, dir.path()).unwrap();
        assert_eq!(s.formation.window, "join+transfer");
        // The window is each vehicle's join and transfer, from the transfer's start (600 s)
        // to its arrival: its count is the stages' samples.
        let (mut in_stages, mut starts) = (0, Vec::new());
        for st in &s.stages {
            if st.name == "join" || st.name == "transfer" {
                in_stages += st.samples;
            }
            if st.name == "join" {
                starts.push(st.t_start_s);
            }
        }
        assert_eq!(s.formation.moving.samples, in_stages, "{overrides:?}");
        assert_eq!(starts, vec![600.0; 6], "{overrides:?}");
        counts.push((overrides[overrides.len() - 1], s.formation.moving.samples));
    }
    // Strategies whose structure moves on the mission's schedule: 6 vehicles × 227 s. The
    // tight virtual structure slows its structure for stragglers, so it arrives later.
    for (name, n) in &counts[..4] {
        assert_eq!(*n, 6 * 227, "{name}");
    }
    assert!(counts[4].1 > 6 * 227, "{counts:?}");
}
