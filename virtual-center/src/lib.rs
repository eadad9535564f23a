//! `virtual-center`: stage 1 and 2 of the virtual structure over Zenoh. It moves
//! each group's virtual center along its path and publishes `<ns>/vc/<group>/state`
//! and `<ns>/vc/<group>/ref/<id>`: on every tick of the simulation clock when one
//! runs, else at its rate in wall time from its own start.

use std::sync::Arc;
use std::time::Duration;

use socioform_core::scenario::Scenario;
use socioform_net::clock::wall_now;
use socioform_net::{Bus, FollowedClock};
use socioform_wire::{Clock, Keys, Reference, VcState, SCHEMA};
use tokio::sync::Notify;

/// Options of a run.
#[derive(Debug, Clone)]
pub struct Options {
    /// Publications per second in wall-clock mode.
    pub rate_hz: f64,
    /// Wall seconds to listen for a simulation clock before publishing in wall
    /// time, so a simulated lab never hears wall-time references.
    pub wall_start_delay: f64,
}

/// Publishes the state and the references of every group at path time `t`,
/// stamped `stamp`.
pub async fn publish_all(
    bus: &Bus,
    keys: &Keys,
    s: &Scenario,
    t: f64,
    stamp: f64,
) -> anyhow::Result<()> {
    for g in &s.groups {
        let c = g.path.state(t - g.start_time);
        let state = VcState {
            schema: SCHEMA,
            stamp,
            group: g.name.clone(),
            x: c.position.x,
            y: c.position.y,
            heading: c.heading,
            vx: c.velocity.x,
            vy: c.velocity.y,
            yaw_rate: c.yaw_rate,
            finished: c.finished,
        };
        bus.put(&keys.vc_state(&g.name), &state).await?;
        for &i in &g.members {
            let r = &s.robots[i];
            let reference = c.reference(r.offset);
            let m = Reference {
                schema: SCHEMA,
                stamp,
                group: g.name.clone(),
                id: r.id,
                x: reference.position.x,
                y: reference.position.y,
                vx: reference.velocity.x,
                vy: reference.velocity.y,
            };
            bus.put(&keys.vc_ref(&g.name, r.id), &m).await?;
        }
    }
    Ok(())
}

/// Runs until `shutdown` resolves.
pub async fn run(
    bus: Bus,
    keys: Keys,
    scenario: Scenario,
    opts: Options,
    shutdown: impl std::future::Future<Output = ()>,
) -> anyhow::Result<()> {
    let clock = FollowedClock::default();
    let tick = Arc::new(Notify::new());
    let _token = bus.alive(&keys.alive("virtual-center", "0")).await?;
    let _clock_sub = {
        let clock = clock.clone();
        let tick = tick.clone();
        let drops = bus.drops.clone();
        bus.subscribe::<Clock, _>(&keys.sim_clock(), move |key, c| {
            if clock.tick(c.stamp, c.time_scale, c.running) {
                tick.notify_one();
            } else {
                drops.drop_one("clock", "out-of-sequence", key);
            }
        })
        .await?
    };
    let start_wall = wall_now();
    let period = Duration::from_secs_f64(1.0 / opts.rate_hz.clamp(0.1, 1000.0));
    let mut timer = tokio::time::interval(period);
    timer.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tokio::pin!(shutdown);
    tracing::info!(groups = scenario.groups.len(), "virtual-center running");
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            _ = tick.notified() => {
                let t = clock.now();
                publish_all(&bus, &keys, &scenario, t, t).await?;
            }
            _ = timer.tick() => {
                if !clock.simulated() && wall_now() - start_wall >= opts.wall_start_delay {
                    let now = wall_now();
                    publish_all(&bus, &keys, &scenario, now - start_wall, now).await?;
                }
            }
        }
    }
    tracing::info!(dropped = ?bus.drops.snapshot(), "virtual-center stopping");
    Ok(())
}
