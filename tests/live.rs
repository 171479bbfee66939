//! `caging run --live`: the run's channels are served over the Foxglove WebSocket protocol while
//! it goes on, and a client sees the scene.

mod common;

use std::net::TcpStream;
use std::time::{Duration, Instant};

use caging::recording::SCENE;
use caging::report::Outcome;
use common::*;
use foxglove::Decode;
use foxglove::messages::SceneUpdate;
use foxglove::ws_protocol::client::{Subscribe, Subscription};
use foxglove::ws_protocol::server::ServerMessage;
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

/// The Foxglove WebSocket protocol, v1, as this SDK's server names it (it took over from
/// `foxglove.websocket.v1`; `foxglove.sdk.v1.1` would advertise schemas through a table).
const SUBPROTOCOL: &str = "foxglove.sdk.v1";

fn connect(port: u16) -> WebSocket<TcpStream> {
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .expect("a websocket request");
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        SUBPROTOCOL.parse().expect("a header value"),
    );
    let stream = TcpStream::connect(("127.0.0.1", port)).expect("connect to the live server");
    // A failure guard only: every wait below is for a message the server sends.
    stream
        .set_read_timeout(Some(Duration::from_secs(60)))
        .expect("read timeout");
    let (socket, response) = tungstenite::client(request, stream).expect("websocket handshake");
    assert_eq!(
        response
            .headers()
            .get("Sec-WebSocket-Protocol")
            .map(|v| v.to_str().unwrap_or_default()),
        Some(SUBPROTOCOL),
        "the server speaks the Foxglove protocol"
    );
    socket
}

/// Reads messages until the scene channel is advertised; returns its channel id.
fn scene_channel(socket: &mut WebSocket<TcpStream>) -> u64 {
    loop {
        let message = socket
            .read()
            .expect("a message before the scene is advertised");
        let Message::Text(text) = message else {
            continue;
        };
        if let Ok(ServerMessage::Advertise(advertise)) = ServerMessage::parse_json(&text)
            && let Some(channel) = advertise.channels.iter().find(|c| c.topic == SCENE)
        {
            assert_eq!(channel.encoding, "protobuf");
            assert_eq!(channel.schema_name, "foxglove.SceneUpdate");
            return channel.id;
        }
    }
}

/// Reads messages until a scene update arrives on subscription `id`.
fn first_scene(socket: &mut WebSocket<TcpStream>, id: u32) -> SceneUpdate {
    loop {
        let message = socket.read().expect("a scene update before the run ends");
        let Message::Binary(data) = message else {
            continue;
        };
        if let Ok(ServerMessage::MessageData(data)) = ServerMessage::parse_binary(&data)
            && data.subscription_id == id
        {
            return SceneUpdate::decode(&data.data[..]).expect("a SceneUpdate");
        }
    }
}

#[test]
fn a_live_client_sees_the_scene_while_a_lockstep_run_reaches_the_goal() {
    let _group = one_group_at_a_time();
    let out = out_dir("live-lockstep");
    let launcher = Watched::spawn(&[
        "run",
        "--quiet",
        "--mode",
        "lockstep",
        "--live",
        "127.0.0.1:0",
        "--out",
        out.to_str().unwrap(),
    ]);
    let line = launcher.wait_for("live view on ws://", Duration::from_secs(60), |_| {});
    let port: u16 = line
        .split("ws://")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|address| address.rsplit(':').next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no port in {line:?}"));

    let mut socket = connect(port);
    let channel = scene_channel(&mut socket);
    let subscription = 1;
    let subscribe = Subscribe::new([Subscription::new(subscription, channel)]);
    socket
        .send(Message::text(
            serde_json::to_string(&subscribe).expect("a subscribe message"),
        ))
        .expect("subscribe");
    let started = Instant::now();
    let scene = first_scene(&mut socket, subscription);
    let _ = socket.close(None);
    eprintln!("first scene update after {:?}", started.elapsed());

    let robots = caging_runtime::Scenario::builtin_default()
        .resolve()
        .unwrap()
        .robot_count();
    let entity = |id: &str| {
        scene
            .entities
            .iter()
            .find(|e| e.id == id)
            .unwrap_or_else(|| panic!("no entity {id} in {scene:?}"))
    };
    let object = entity("object");
    assert_eq!(object.frame_id, "object");
    let triangle_vertices: usize = object.triangles.iter().map(|t| t.points.len()).sum();
    assert_eq!(triangle_vertices, 3, "the triangular box is one triangle");
    for i in 0..robots {
        let robot = entity(&format!("robot-{i}"));
        assert_eq!(robot.frame_id, format!("robot-{i}"));
        assert_eq!(
            robot
                .triangles
                .iter()
                .map(|t| t.points.len())
                .sum::<usize>(),
            6,
            "robot-{i}'s rectangle is two triangles"
        );
        assert!(
            !entity(&format!("c_obstacle/robot-{i}")).lines.is_empty(),
            "robot-{i} has a C-obstacle"
        );
    }

    let output = launcher.finish(Duration::from_secs(300));
    let report = run_report(&out);
    assert_eq!(
        report.outcome,
        Outcome::GoalReached,
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let _ = std::fs::remove_dir_all(&out);
}
