//! The bridge as a process: two bridges on one machine, each on its own iceoryx2 namespace
//! (`--local-run-id`), joined over Zenoh on the loopback interface.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use caging_bridge::BridgeReport;
use caging_bridge::layout::{Wire, encode};
use caging_runtime::{Control, Limits, Publisher, RunNamespace, Subscriber, Topic, create_node};
use zenoh::Wait;

/// A bridge child: stopped with SIGTERM and reaped on drop.
struct Bridge {
    child: Option<Child>,
    stats: PathBuf,
}

impl Bridge {
    fn start(run_id: &str, host: &str, args: &[&str]) -> Self {
        let stats =
            PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("bridge-{run_id}-{host}.json"));
        let _ = std::fs::remove_file(&stats);
        let child = Command::new(env!("CARGO_BIN_EXE_caging-bridge"))
            .args(["run", "--run-id", run_id, "--host", host, "--robots", "1"])
            .args(["--local-run-id", &format!("{run_id}{host}")])
            .args(args)
            .arg("--stats-out")
            .arg(&stats)
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .spawn()
            .expect("start caging-bridge");
        Self {
            child: Some(child),
            stats,
        }
    }

    /// Stops the bridge and returns what it counted.
    fn stop(mut self) -> BridgeReport {
        self.terminate();
        let text = std::fs::read_to_string(&self.stats).expect("the bridge wrote its counters");
        serde_json::from_str(&text).expect("counters are a BridgeReport")
    }

    fn terminate(&mut self) {
        let Some(mut child) = self.child.take() else {
            return;
        };
        // SAFETY: kill with the PID of our own, unreaped child.
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            match child.try_wait() {
                Ok(Some(status)) => {
                    assert!(status.success(), "the bridge exited with {status}");
                    return;
                }
                _ if Instant::now() > deadline => {
                    let _ = child.kill();
                    let _ = child.wait();
                    panic!("the bridge did not stop on SIGTERM");
                }
                _ => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn port(offset: u16) -> u16 {
    20_000 + (std::process::id() % 20_000) as u16 + offset
}

fn control(sequence: u64) -> Control {
    let mut c = Control::ZERO;
    c.sequence = sequence;
    c.command.vx = 0.1;
    c
}

fn route<'a>(
    report: &'a BridgeReport,
    name: &str,
    direction: &str,
) -> &'a caging_bridge::RouteReport {
    report
        .routes
        .iter()
        .find(|r| r.route == name && r.direction == direction)
        .unwrap_or_else(|| panic!("no {direction} route {name}: {report:?}"))
}

/// Removes what the test's namespaces hold and checks nothing is left in /dev/shm.
fn remove_runs(namespaces: &[&RunNamespace]) {
    for ns in namespaces {
        caging_runtime::liveliness::remove_run(ns).unwrap();
        assert!(caging_runtime::liveliness::shm_entries(ns).is_empty());
    }
}

/// Robot 0's Control route from host X to host Y, as the test sees it: a publisher on X's
/// namespace and a subscriber on Y's (the bridges are the test's own).
struct ControlRoute {
    namespaces: [RunNamespace; 2],
    publisher: Publisher<Control>,
    subscriber: Subscriber<Control>,
    nodes: [caging_runtime::IpcNode; 2],
}

impl ControlRoute {
    fn open(run_id: &str) -> Self {
        let ns = |host: &str| RunNamespace::new(&format!("{run_id}{host}")).unwrap();
        let namespaces = [ns("X"), ns("Y")];
        let nodes = [
            create_node(&namespaces[0], "test-x").unwrap(),
            create_node(&namespaces[1], "test-y").unwrap(),
        ];
        let publisher =
            Publisher::<Control>::create(&nodes[0], &namespaces[0], Topic::Control(0)).unwrap();
        let subscriber = Subscriber::<Control>::create_recording(
            &nodes[1],
            &namespaces[1],
            Topic::Control(0),
            Limits::for_robots(1),
        )
        .unwrap();
        Self {
            namespaces,
            publisher,
            subscriber,
            nodes,
        }
    }

    /// Publishes numbered Controls 10 ms apart until one arrives on Y (the bridges connect in
    /// their own time); returns it and how many were sent.
    fn publish_until_one_crosses(&mut self) -> (Control, u64) {
        let deadline = Instant::now() + Duration::from_secs(30);
        let mut sequence = 0;
        loop {
            self.publisher.publish(&control(sequence)).unwrap();
            sequence += 1;
            std::thread::sleep(Duration::from_millis(10));
            if let Some(c) = self.subscriber.latest().unwrap() {
                return (c, sequence);
            }
            assert!(Instant::now() < deadline, "no Control crossed in 30 s");
        }
    }

    fn remove(self) {
        let Self {
            namespaces,
            publisher,
            subscriber,
            nodes,
        } = self;
        drop((publisher, subscriber, nodes));
        remove_runs(&[&namespaces[0], &namespaces[1]]);
    }
}

#[test]
fn a_control_published_on_one_host_arrives_on_the_other_validated() {
    let run_id = format!("bt{}a", std::process::id());
    let endpoint = format!("tcp/127.0.0.1:{}", port(0));
    let x = Bridge::start(&run_id, "X", &["--out", "control/0", "--listen", &endpoint]);
    let y = Bridge::start(&run_id, "Y", &["--in", "control/0", "--connect", &endpoint]);
    let mut control_route = ControlRoute::open(&run_id);
    let (received, sent) = control_route.publish_until_one_crosses();
    assert!(received.sequence < sent);
    assert_eq!(received.command.vx, 0.1);
    let report_x = x.stop();
    let report_y = y.stop();
    assert!(
        route(&report_x, "control/0", "out").forwarded >= 1,
        "{report_x:?}"
    );
    assert!(
        route(&report_y, "control/0", "in").forwarded >= 1,
        "{report_y:?}"
    );
    assert_eq!(route(&report_y, "control/0", "in").refused, 0);
    control_route.remove();
}

#[test]
fn a_peer_with_another_layout_is_refused_and_an_invalid_sample_is_dropped_on_receipt() {
    let run_id = format!("bt{}b", std::process::id());
    let endpoint = format!("tcp/127.0.0.1:{}", port(1));
    let y = Bridge::start(&run_id, "Y", &["--in", "control/0", "--listen", &endpoint]);
    let ns_y = RunNamespace::new(&format!("{run_id}Y")).unwrap();
    let node_y = create_node(&ns_y, "test-y").unwrap();
    let mut subscriber = Subscriber::<Control>::create_recording(
        &node_y,
        &ns_y,
        Topic::Control(0),
        Limits::for_robots(1),
    )
    .unwrap();
    let session = zenoh::open(
        caging_bridge::bridge::zenoh_config(&[], std::slice::from_ref(&endpoint)).unwrap(),
    )
    .wait()
    .unwrap();
    let publisher = session
        .declare_publisher(format!("caging/{run_id}/control/0"))
        .wait()
        .unwrap();
    let ours = Control::layout();
    let mut theirs = ours.clone();
    theirs.fields.reverse();
    let mut invalid = control(1);
    invalid.command.vx = f64::NAN;
    let mut frame = Vec::new();
    // The foreign frames go first on the same key, so by the time a good one arrives the bad
    // ones have been judged (one publisher, one subscriber: Zenoh keeps their order).
    let deadline = Instant::now() + Duration::from_secs(30);
    let received = loop {
        encode(&control(0), &theirs.header(), &mut frame);
        publisher.put(frame.clone()).wait().unwrap();
        encode(&invalid, &ours.header(), &mut frame);
        publisher.put(frame.clone()).wait().unwrap();
        encode(&control(2), &ours.header(), &mut frame);
        publisher.put(frame.clone()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(20));
        if let Some(c) = subscriber.latest().unwrap() {
            break c;
        }
        assert!(Instant::now() < deadline, "nothing crossed in 30 s");
    };
    assert_eq!(
        received.sequence, 2,
        "only the valid sample of our layout crosses"
    );
    assert_eq!(
        subscriber.rejected(),
        0,
        "the bridge dropped the invalid one itself"
    );
    let report = y.stop();
    let r = route(&report, "control/0", "in");
    assert!(r.refused >= 1 && r.rejected >= 1, "{r:?}");
    let refusal = report.first_refusal.expect("the refusal is reported");
    assert!(
        refusal.contains("caging::Control") && refusal.contains("another layout"),
        "{refusal}"
    );
    drop((publisher, session));
    drop((subscriber, node_y));
    remove_runs(&[&ns_y]);
}

/// Waits until `namespace` lists a live node named `name` (the bridge is past opening its
/// Zenoh session: its local threads make their nodes after it).
fn wait_for_node(namespace: &RunNamespace, name: &str) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while !caging_runtime::liveliness::list_nodes(namespace)
        .unwrap_or_default()
        .iter()
        .any(|n| n.alive && n.name == name)
    {
        assert!(Instant::now() < deadline, "no node {name} in 30 s");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_bridge_started_before_its_peer_listens_connects_once_the_peer_is_up() {
    let run_id = format!("bt{}c", std::process::id());
    let endpoint = format!("tcp/127.0.0.1:{}", port(2));
    // The connecting side first: its first attempt is refused, nobody listens yet.
    let y = Bridge::start(&run_id, "Y", &["--in", "control/0", "--connect", &endpoint]);
    wait_for_node(
        &RunNamespace::new(&format!("{run_id}Y")).unwrap(),
        "bridge-Y-in",
    );
    let x = Bridge::start(&run_id, "X", &["--out", "control/0", "--listen", &endpoint]);
    let mut control_route = ControlRoute::open(&run_id);
    control_route.publish_until_one_crosses();
    let report_y = y.stop();
    x.stop();
    assert!(route(&report_y, "control/0", "in").forwarded >= 1);
    control_route.remove();
}

/// Host X's bridge carrying `route` out (listening), host Y's carrying it in (connecting), and
/// a node of the test's on each host's namespace.
struct TwoHosts {
    x: Bridge,
    y: Bridge,
    namespaces: [RunNamespace; 2],
    nodes: [caging_runtime::IpcNode; 2],
}

impl TwoHosts {
    fn start(tag: char, port_offset: u16, route: &str) -> Self {
        let run_id = format!("bt{}{tag}", std::process::id());
        let endpoint = format!("tcp/127.0.0.1:{}", port(port_offset));
        let x = Bridge::start(&run_id, "X", &["--out", route, "--listen", &endpoint]);
        let y = Bridge::start(&run_id, "Y", &["--in", route, "--connect", &endpoint]);
        let ns = |host: &str| RunNamespace::new(&format!("{run_id}{host}")).unwrap();
        let namespaces = [ns("X"), ns("Y")];
        let nodes = [
            create_node(&namespaces[0], "test-x").unwrap(),
            create_node(&namespaces[1], "test-y").unwrap(),
        ];
        Self {
            x,
            y,
            namespaces,
            nodes,
        }
    }

    /// Stops both bridges: X's counters, then Y's.
    fn stop(self) -> (BridgeReport, BridgeReport, [RunNamespace; 2]) {
        let Self {
            x,
            y,
            namespaces,
            nodes,
        } = self;
        let reports = (x.stop(), y.stop());
        drop(nodes);
        (reports.0, reports.1, namespaces)
    }
}

#[test]
fn a_forwarded_estimate_wakes_the_agent_that_waits_for_it_after_it_is_published() {
    use caging_runtime::Estimate;
    use caging_runtime::lockstep::{Wake, estimate_participant};
    let hosts = TwoHosts::start('d', 3, "estimate/0");
    let ([ns_x, ns_y], [node_x, node_y]) = (&hosts.namespaces, &hosts.nodes);
    let publisher = Publisher::<Estimate>::create(node_x, ns_x, Topic::Estimate(0)).unwrap();
    // The agent's side on Y: its estimate subscriber, and its wake-up, which nothing on Y but
    // the bridge raises.
    let mut estimates = Subscriber::<Estimate>::create_recording(
        node_y,
        ns_y,
        Topic::Estimate(0),
        Limits::for_robots(1),
    )
    .unwrap();
    let wake = Wake::create(node_y, ns_y, &estimate_participant(0)).unwrap();
    let mut estimate = Estimate::ZERO;
    estimate.robot_count = 1;
    let in_ms = |ms: u64| caging_runtime::clock::monotonic_ns() + ms * 1_000_000;
    // Until the bridges are connected: publish until a wake-up comes with an estimate.
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        assert!(Instant::now() < deadline, "no wake-up in 30 s");
        estimate.sequence += 1;
        publisher.publish(&estimate).unwrap();
        if wake.wait_until(in_ms(50)).unwrap() && estimates.latest().unwrap().is_some() {
            break;
        }
    }
    // Quiet: no wake-up pending, nothing unread.
    while wake.wait_until(in_ms(200)).unwrap() {}
    let _ = estimates.latest().unwrap();
    // One estimate: its wake-up comes, and the estimate is there when it does.
    estimate.sequence = 1_000_000;
    publisher.publish(&estimate).unwrap();
    assert!(
        wake.wait_until(in_ms(10_000)).unwrap(),
        "no wake-up for the estimate in 10 s"
    );
    let received = estimates.latest().unwrap();
    assert_eq!(received.map(|e| e.sequence), Some(1_000_000));
    drop((publisher, wake, estimates));
    let (_, report_y, [ns_x, ns_y]) = hosts.stop();
    let r = route(&report_y, "estimate/0", "in");
    assert!(r.woken >= 1 && r.woken <= r.forwarded, "{r:?}");
    remove_runs(&[&ns_x, &ns_y]);
}

#[test]
fn a_sample_that_fails_validation_on_its_own_host_is_counted_there_and_the_valid_ones_cross() {
    use caging_runtime::WorldState;
    let hosts = TwoHosts::start('e', 4, "world_state");
    let ([ns_x, ns_y], [node_x, node_y]) = (&hosts.namespaces, &hosts.nodes);
    let publisher = Publisher::<WorldState>::create(node_x, ns_x, Topic::WorldState).unwrap();
    let mut worlds = Subscriber::<WorldState>::create_recording(
        node_y,
        ns_y,
        Topic::WorldState,
        Limits::for_robots(1),
    )
    .unwrap();
    // The bridges run with one robot: a WorldState of none is rejected on X (it once made a
    // whole benchmark case arrive empty without a word).
    let mut wrong = WorldState::ZERO;
    wrong.robot_count = 0;
    let mut right = WorldState::ZERO;
    right.robot_count = 1;
    let deadline = Instant::now() + Duration::from_secs(30);
    let received = loop {
        wrong.tick += 1;
        right.tick = wrong.tick;
        publisher.publish(&wrong).unwrap();
        publisher.publish(&right).unwrap();
        std::thread::sleep(Duration::from_millis(10));
        if let Some(w) = worlds.latest().unwrap() {
            break w;
        }
        assert!(Instant::now() < deadline, "no WorldState crossed in 30 s");
    };
    assert_eq!(received.robot_count, 1);
    drop((publisher, worlds));
    let (report_x, report_y, [ns_x, ns_y]) = hosts.stop();
    let out = route(&report_x, "world_state", "out");
    assert!(out.local_rejected >= 1 && out.forwarded >= 1, "{out:?}");
    // Only the wrong ones are rejected, only the right ones forwarded.
    assert!(
        out.local_rejected <= wrong.tick && out.forwarded <= right.tick,
        "{} published of each: {out:?}",
        wrong.tick
    );
    assert_eq!(route(&report_y, "world_state", "in").rejected, 0);
    remove_runs(&[&ns_x, &ns_y]);
}
