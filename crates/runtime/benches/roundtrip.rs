//! Runtime benchmarks: message round trip in-process and over loopback Zenoh, JSON cost
//! per message, and the in-process walk scenario's speed.

use std::hint::black_box;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use runtime::components::build_component;
use runtime::msg::{SensorReading, decode, encode_into};
use runtime::node::ZenohOptions;
use runtime::scenario::{Scenario, build_in_process};
use runtime::{InProcess, Message, Topic};
use zenoh::Wait;

fn table(s: &str) -> toml::Value {
    toml::Value::Table(toml::from_str(s).unwrap())
}

fn inprocess_roundtrip(c: &mut Criterion) {
    // Counter and echo both at 1 kHz: every base step carries one ping and one pong.
    let mut s = InProcess::new("bench");
    s.add(build_component("counter", table("rate_hz = 1000.0")).unwrap())
        .unwrap();
    s.add(build_component("echo", table("rate_hz = 1000.0")).unwrap())
        .unwrap();
    s.start().unwrap();
    c.bench_function("inprocess_ping_pong_step", |b| b.iter(|| s.step().unwrap()));
}

fn sensor_reading() -> SensorReading {
    let mut m = SensorReading {
        joint_position: (0..30).map(|i| 0.01 * i as f64 + 1e-7).collect(),
        joint_velocity: (0..30).map(|i| -0.02 * i as f64 + 3e-9).collect(),
        imu_orientation: [0.999, 0.01, -0.02, 0.003],
        imu_angular_velocity: [0.01, 0.02, 0.03],
        imu_linear_acceleration: [0.1, -0.2, 9.81],
        right_foot_wrench: [1.0, 2.0, 284.5, 0.1, 0.2, 0.3],
        left_foot_wrench: [1.0, 2.0, 284.5, 0.1, 0.2, 0.3],
        ..Default::default()
    };
    m.header.schema = SensorReading::SCHEMA.into();
    m.header.version = 1;
    m.header.robot = "hrp2".into();
    m
}

fn json_cost(c: &mut Criterion) {
    let m = sensor_reading();
    let mut buf = Vec::new();
    encode_into(&m, &mut buf);
    eprintln!("SensorReading (30 joints) JSON size: {} bytes", buf.len());
    c.bench_function("json_encode_sensor_reading", |b| {
        b.iter(|| encode_into(black_box(&m), &mut buf))
    });
    encode_into(&m, &mut buf);
    c.bench_function("json_decode_validate_sensor_reading", |b| {
        b.iter(|| decode::<SensorReading>("sensors", "hrp2", black_box(&buf)).unwrap())
    });
}

fn zenoh_roundtrip(c: &mut Criterion) {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let a = ZenohOptions {
        listen: vec![ep.clone()],
        ..ZenohOptions::default()
    }
    .open()
    .unwrap();
    let b = ZenohOptions {
        connect: vec![ep],
        ..ZenohOptions::default()
    }
    .open()
    .unwrap();
    let ping_key = runtime::topic::key_expr("bench", Topic::Ping);
    let pong_key = runtime::topic::key_expr("bench", Topic::Pong);
    // b echoes every ping as a pong.
    let b_pub = b
        .declare_publisher(pong_key.clone())
        .express(true)
        .wait()
        .unwrap();
    let _b_sub = b
        .declare_subscriber(ping_key.clone())
        .callback(move |s| {
            let _ = b_pub.put(s.payload().to_bytes().into_owned()).wait();
        })
        .wait()
        .unwrap();
    let (tx, rx) = mpsc::sync_channel::<Vec<u8>>(16);
    let _a_sub = a
        .declare_subscriber(pong_key)
        .callback(move |s| {
            let _ = tx.try_send(s.payload().to_bytes().into_owned());
        })
        .wait()
        .unwrap();
    let a_pub = a.declare_publisher(ping_key).express(true).wait().unwrap();
    let mut buf = Vec::new();
    encode_into(&sensor_reading(), &mut buf);
    // Warm up until the route exists.
    let t0 = Instant::now();
    loop {
        a_pub.put(buf.clone()).wait().unwrap();
        if rx.recv_timeout(Duration::from_millis(100)).is_ok() {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "no zenoh route");
    }
    c.bench_function("zenoh_loopback_roundtrip_sensor_json", |bch| {
        bch.iter_custom(|iters| {
            let t = Instant::now();
            for _ in 0..iters {
                a_pub.put(buf.clone()).wait().unwrap();
                let m = rx.recv_timeout(Duration::from_secs(1)).unwrap();
                black_box(decode::<SensorReading>("sensors", "hrp2", &m).unwrap());
            }
            t.elapsed()
        })
    });
}

fn walk_scenario(c: &mut Criterion) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/walk.toml");
    let sc = Scenario::from_file(&path).unwrap();
    let mut s = build_in_process(&sc).unwrap();
    s.start().unwrap();
    // One base step = 1 ms of simulated time (robot tick, motion generator every 5th).
    c.bench_function("walk_scenario_1ms_step", |b| b.iter(|| s.step().unwrap()));
    let t = Instant::now();
    let mut s = build_in_process(&sc).unwrap();
    s.run_until((sc.duration_s * 1e9) as u64, u64::MAX, |_| {})
        .unwrap();
    let wall = t.elapsed().as_secs_f64();
    eprintln!(
        "walk scenario: {:.1} s simulated in {:.3} s wall = {:.0}x real time",
        sc.duration_s,
        wall,
        sc.duration_s / wall
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_secs(1));
    targets = inprocess_roundtrip, json_cost, zenoh_roundtrip, walk_scenario
}
criterion_main!(benches);
