//! The Zenoh transport on loopback (tcp/127.0.0.1, multicast scouting off): two robots and a base station;
//! a link dropped for 10 s and restored catches up through the snapshot queryable; garbled messages, a
//! robot publishing under another's id and a robot not accepted are refused and counted, never merged.

use std::time::{Duration, Instant};

use fleet::transport::{RobotLink, StationLink, StationLoop, ZenohSettings};
use fleet::wire::{self, Message, Payload, PoseReport};
use fleet::{Station, StationConfig};
use ogm::{GridConfig, OccupancyGrid, Pose2};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

fn station_settings(port: u16) -> ZenohSettings {
    ZenohSettings {
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        ..ZenohSettings::default()
    }
}

fn robot_settings(port: u16) -> ZenohSettings {
    ZenohSettings {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        ..ZenohSettings::default()
    }
}

fn station_cfg(robots: Option<Vec<String>>) -> StationConfig {
    let mut start_poses = std::collections::BTreeMap::new();
    start_poses.insert("robot1".to_string(), Pose2::default());
    start_poses.insert(
        "robot2".to_string(),
        Pose2 {
            x_m: 20.0,
            y_m: 0.0,
            yaw_rad: 0.0,
        },
    );
    StationConfig {
        grid: GridConfig::with_resolution(0.05),
        align: Default::default(),
        robots,
        start_poses,
        start_hints: Default::default(),
    }
}

fn grid() -> OccupancyGrid {
    OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap()
}

/// A wall ahead at `x_m` from `y0` to `y0 + 2`, seen from the origin.
fn see_wall(g: &mut OccupancyGrid, x_m: f32, y0: f32) {
    let pts: Vec<[f32; 2]> = (0..40).map(|i| [x_m, y0 + 0.05 * i as f32]).collect();
    g.insert_scan_octomap([0.0, 0.0], &pts, Some(16.0));
}

fn same_map(a: &OccupancyGrid, b: &OccupancyGrid) -> bool {
    let ca: Vec<_> = a.known_cells().collect();
    let cb: Vec<_> = b.known_cells().collect();
    ca.len() == cb.len()
        && ca
            .iter()
            .zip(&cb)
            .all(|(x, y)| x.kx == y.kx && x.ky == y.ky && (x.logodds - y.logodds).abs() <= 1e-3)
}

fn open_robot(id: &str, port: u16) -> RobotLink {
    RobotLink::open(id, 0.05, &robot_settings(port)).expect("robot session")
}

/// Publishes until the station has applied this robot's newest update (puts made before the link's
/// routes exist are lost, as on any pub/sub; the next update's gap or the pose's sequence number
/// recovers them).
fn publish_until_seen(sl: &mut StationLoop, robots: &mut [(&mut RobotLink, &OccupancyGrid)]) -> bool {
    let end = Instant::now() + Duration::from_secs(20);
    while Instant::now() < end {
        for (link, g) in robots.iter_mut() {
            link.publish_map(g, 1).unwrap();
            link.publish_pose(PoseReport::default(), 1).unwrap();
        }
        sl.run_for(Duration::from_millis(200));
        let all = robots.iter().all(|(link, g)| {
            sl.station
                .robots()
                .get(link.robot())
                .is_some_and(|r| r.map.seq() == link.map_seq() && same_map(r.map.grid(), g))
        });
        if all {
            return true;
        }
    }
    false
}

#[test]
fn two_robots_a_dropped_link_catches_up_through_the_queryable() {
    let port = free_port();
    let link = StationLink::open(&station_settings(port)).expect("station session");
    let mut sl = StationLoop::new(
        link,
        Station::new(station_cfg(None)).unwrap(),
        Duration::from_millis(200),
        Duration::from_millis(500),
    );
    let mut r1 = open_robot("robot1", port);
    let mut r2 = open_robot("robot2", port);
    let (mut g1, mut g2) = (grid(), grid());
    see_wall(&mut g1, 3.0, 0.0);
    see_wall(&mut g2, 2.0, -1.0);
    assert!(
        publish_until_seen(&mut sl, &mut [(&mut r1, &g1), (&mut r2, &g2)]),
        "both maps reach the station"
    );
    sl.update_now();
    // Both maps are in the fused map, each where its start pose puts it.
    assert!(sl.station.fused().is_occupied(3.0, 1.0));
    assert!(sl.station.fused().is_occupied(22.0, 0.0));

    // The station's link drops for 10 s; the robots go on mapping and publishing to nobody.
    let bytes_before = sl.link.bytes.load(std::sync::atomic::Ordering::Relaxed);
    let StationLoop { link, station, .. } = sl;
    link.close();
    let t0 = Instant::now();
    let mut k = 0;
    while t0.elapsed() < Duration::from_secs(10) {
        // Each new wall in a direction of its own, so no later ray crosses an earlier one.
        see_wall(&mut g1, 4.0, 3.0 + 2.5 * k as f32);
        see_wall(&mut g2, -3.0, 2.0 + 2.5 * k as f32);
        r1.publish_map(&g1, 2).unwrap();
        r2.publish_map(&g2, 2).unwrap();
        k += 1;
        std::thread::sleep(Duration::from_millis(500));
    }
    assert!(r1.map_seq() >= 10, "{}", r1.map_seq());
    let seq_at_drop = station.robots()["robot1"].map.seq();
    assert!(seq_at_drop < r1.map_seq());

    // Restored: a new session on the same endpoint, the same station state.
    let link = StationLink::open(&station_settings(port)).expect("station session again");
    let mut sl = StationLoop::new(
        link,
        station,
        Duration::from_millis(200),
        Duration::from_millis(500),
    );
    // The robots' maps no longer change: only their poses (which carry the map's sequence number) tell the
    // station it is behind, and the queryable fills the gap.
    let caught_up = {
        let end = Instant::now() + Duration::from_secs(30);
        let mut ok = false;
        while Instant::now() < end && !ok {
            r1.publish_pose(PoseReport::default(), 3).unwrap();
            r2.publish_pose(PoseReport::default(), 3).unwrap();
            sl.run_for(Duration::from_millis(300));
            ok = [(&r1, &g1), (&r2, &g2)].iter().all(|(link, g)| {
                sl.station
                    .robots()
                    .get(link.robot())
                    .is_some_and(|r| r.map.seq() == link.map_seq() && same_map(r.map.grid(), g))
            });
        }
        ok
    };
    assert!(caught_up, "the station caught up through the snapshot queryable");
    assert!(
        sl.snapshot_replies >= 2,
        "{} snapshot replies",
        sl.snapshot_replies
    );
    assert!(r1.counters().snapshots.load(std::sync::atomic::Ordering::Relaxed) >= 1);
    sl.update_now();
    assert!(sl.station.fused().is_occupied(4.0, 3.5));
    assert!(sl.station.fused().is_occupied(17.0, 2.5));
    assert_eq!(sl.station.refused_total(), 0, "{:?}", sl.station.refused());
    let _ = bytes_before;

    // robot2 drops out for good: its last map stays in the fused map.
    r2.close();
    sl.run_for(Duration::from_millis(500));
    sl.update_now();
    assert!(sl.station.fused().is_occupied(17.0, 2.5));
    r1.close();
}

#[test]
fn garbled_wrong_id_and_unknown_robots_are_refused_and_counted() {
    let port = free_port();
    let link = StationLink::open(&station_settings(port)).expect("station session");
    let accepted = Some(vec!["robot1".to_string(), "robot2".to_string()]);
    let mut sl = StationLoop::new(
        link,
        Station::new(station_cfg(accepted)).unwrap(),
        Duration::from_millis(100),
        Duration::from_millis(500),
    );
    let mut r1 = open_robot("robot1", port);
    let mut g1 = grid();
    see_wall(&mut g1, 3.0, 0.0);
    assert!(publish_until_seen(&mut sl, &mut [(&mut r1, &g1)]));
    sl.update_now();
    let fused_before: Vec<_> = sl.station.fused().known_cells().collect();

    // robot2's key carries: garbage, a valid map message that says it is robot1, and a map whose bytes were
    // flipped on the way. "intruder" is not accepted.
    let rogue = open_robot("robot2", port);
    let intruder = open_robot("intruder", port);
    let mut other = grid();
    see_wall(&mut other, -5.0, 5.0);
    let update = fleet::TileTracker::new().update(&other).unwrap();
    let as_robot1 = wire::encode(&Message {
        robot: "robot1".into(),
        seq: 99,
        stamp_ns: 0,
        payload: Payload::Map(update.clone()),
    });
    let mut flipped = wire::encode(&Message {
        robot: "robot2".into(),
        seq: 1,
        stamp_ns: 0,
        payload: Payload::Map(update),
    });
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x10;
    let end = Instant::now() + Duration::from_secs(20);
    let expect = |s: &Station| {
        s.refused().get("garbled").copied().unwrap_or(0) >= 2
            && s.refused().get("wrong_robot").copied().unwrap_or(0) >= 1
            && s.refused().get("unknown_robot").copied().unwrap_or(0) >= 1
    };
    while Instant::now() < end && !expect(&sl.station) {
        rogue.publish_raw("map", b"\x00\xffnot a map".to_vec()).unwrap();
        rogue.publish_raw("map", as_robot1.clone()).unwrap();
        rogue.publish_raw("map", flipped.clone()).unwrap();
        intruder.publish_map(&other, 0).unwrap();
        sl.run_for(Duration::from_millis(300));
    }
    assert!(expect(&sl.station), "refusals: {:?}", sl.station.refused());
    sl.update_now();
    // Nothing of theirs was merged: the fused map and robot1's copy are as before, robot2 and the intruder
    // have no map.
    let fused_after: Vec<_> = sl.station.fused().known_cells().collect();
    assert_eq!(fused_before.len(), fused_after.len());
    assert!(!sl.station.fused().is_occupied(-5.0, 6.0));
    assert!(same_map(sl.station.robots()["robot1"].map.grid(), &g1));
    assert!(
        sl.station
            .robots()
            .get("robot2")
            .is_none_or(|r| r.map.grid().known_cell_count() == 0)
    );
    assert!(!sl.station.robots().contains_key("intruder"));
    rogue.close();
    intruder.close();
    r1.close();
}
