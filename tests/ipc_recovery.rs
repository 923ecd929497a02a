//! Recovery across processes (all as the same user):
//! * a subscriber (this test process) keeps receiving after the publisher process
//!   (`mosts fake-publisher`) is killed with SIGKILL and restarted, without reopening anything;
//! * what a killed publisher left is cleaned up when the next one starts;
//! * a subscriber process killed while it holds samples never blocks the publisher.
//!
//! Child processes are killed and reaped by a guard even when an assertion fails; each test has its
//! own prefix and root. Deadlines below bound waiting only (no timing is asserted).

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use mosts::client::{Client, Wait};
use mosts::publish::services::count_nodes;
use mosts::publish::{fake, GridKind, PublishConfig, Publisher};

const DEADLINE: Duration = Duration::from_secs(30);

struct Root(PublishConfig);

impl Root {
    fn new(test: &str) -> Self {
        let pid = std::process::id();
        Root(PublishConfig::with_prefix_and_root(
            &format!("r{pid}-{test}/"),
            &format!("/tmp/mosts-test-{pid}-{test}"),
        ))
    }
}

impl Drop for Root {
    fn drop(&mut self) {
        // Children are killed by now (guards are declared later, dropped earlier): a fresh node
        // removes what they left in /dev/shm before the metadata directory goes.
        drop(mosts::publish::services::create_node::<
            mosts::publish::services::Ipc,
        >(&self.0, "cleanup"));
        let _ = std::fs::remove_dir_all(&self.0.root_path);
    }
}

/// Kills (SIGKILL) and reaps the child on drop.
struct Guard(Child);

impl Guard {
    fn sigkill(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        self.sigkill();
    }
}

fn fake_publisher(cfg: &PublishConfig, first_frame: u64) -> Guard {
    let child = Command::new(env!("CARGO_BIN_EXE_mosts"))
        .args([
            "fake-publisher",
            "--prefix",
            &cfg.prefix,
            "--root",
            &cfg.root_path,
        ])
        .args([
            "--rate-hz",
            "100",
            "--first-frame",
            &first_frame.to_string(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn mosts fake-publisher");
    Guard(child)
}

/// Receive obstacle grids until `pred(source_frame_id)` holds; returns the frame ids seen.
fn receive_until(client: &Client, mut pred: impl FnMut(u64) -> bool) -> Vec<u64> {
    let start = Instant::now();
    let mut seen = vec![];
    while start.elapsed() < DEADLINE {
        if client.wait(Duration::from_millis(200)).expect("wait") != Wait::Ready {
            continue;
        }
        while client.traversability_image.receive().expect("rx").is_some() {}
        while client.traversability_grid.receive().expect("rx").is_some() {}
        while client.ground_plane.receive().expect("rx").is_some() {}
        while client.status.receive().expect("rx").is_some() {}
        while let Some(g) = client.obstacle_grid.receive().expect("rx") {
            let id = g.header().header.source_frame_id;
            seen.push(id);
            if pred(id) {
                return seen;
            }
        }
    }
    panic!("no matching frame within {DEADLINE:?}; saw {seen:?}");
}

#[test]
fn subscriber_survives_publisher_sigkill_and_restart() {
    let root = Root::new("restart");
    let cfg = &root.0;
    let mut first = fake_publisher(cfg, 1);
    let client = Client::open(cfg).expect("client");
    let mut count = 0;
    receive_until(&client, |_| {
        count += 1;
        count >= 5
    });
    first.sigkill();

    let _second = fake_publisher(cfg, 1000);
    let seen = receive_until(&client, |id| id >= 1005);
    let restarted: Vec<u64> = seen.into_iter().filter(|&id| id >= 1000).collect();
    assert!(
        restarted.windows(2).all(|w| w[0] < w[1]),
        "in order: {restarted:?}"
    );
    // The second publisher removed the node of the killed one.
    let (alive, dead) = count_nodes(cfg).expect("list");
    assert_eq!(dead, 0, "dead nodes left ({alive} alive)");
}

#[test]
fn killed_publisher_leftovers_are_cleaned_on_start() {
    let root = Root::new("stale");
    let cfg = &root.0;
    {
        let mut p = fake_publisher(cfg, 1);
        let client = Client::open(cfg).expect("client");
        receive_until(&client, |_| true);
        drop(client);
        p.sigkill();
    }
    let (_, dead) = count_nodes(cfg).expect("list");
    assert_eq!(dead, 1, "the killed publisher's node is left behind");
    let publisher = Publisher::create(cfg).expect("publisher starts over the leftovers");
    assert_eq!(count_nodes(cfg).expect("list"), (1, 0));
    let client = Client::open(cfg).expect("client");
    let mut g = publisher
        .loan_grid(GridKind::Obstacles, &fake::GRID)
        .expect("loan");
    g.frame_mut().source_frame_id = 77;
    fake::fill_grid(g.data_mut(), 77, false);
    g.send().expect("send");
    assert_eq!(receive_until(&client, |id| id == 77), vec![77]);
}

/// Child mode of `dead_subscriber_never_blocks_the_publisher`: hold samples, then wait to be killed.
#[test]
#[ignore = "child process of dead_subscriber_never_blocks_the_publisher"]
fn child_holds_samples() {
    let (Ok(prefix), Ok(root)) = (
        std::env::var("MOSTS_TEST_PREFIX"),
        std::env::var("MOSTS_TEST_ROOT"),
    ) else {
        return;
    };
    let cfg = PublishConfig::with_prefix_and_root(&prefix, &root);
    let client = Client::open(&cfg).expect("client");
    let mut held = vec![];
    while held.len() < 2 {
        client.wait(Duration::from_millis(100)).expect("wait");
        if let Some(g) = client.obstacle_grid.receive().expect("rx") {
            held.push(g);
        }
    }
    println!("holding {} samples", held.len());
    std::thread::sleep(Duration::from_secs(120));
}

#[test]
fn dead_subscriber_never_blocks_the_publisher() {
    let root = Root::new("deadsub");
    let cfg = &root.0;
    let publisher = Publisher::create(cfg).expect("publisher");
    let live = Client::open(cfg).expect("client");
    let mut child = Guard(
        Command::new(std::env::current_exe().expect("test exe"))
            .args(["--exact", "child_holds_samples", "--ignored", "--nocapture"])
            .env("MOSTS_TEST_PREFIX", &cfg.prefix)
            .env("MOSTS_TEST_ROOT", &cfg.root_path)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn child"),
    );
    let (tx, rx) = mpsc::channel();
    let stdout = child.0.stdout.take().expect("piped");
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.contains("holding") {
                let _ = tx.send(());
            }
        }
    });
    let mut seq = 0u64;
    let send = |seq: u64| {
        let mut g = publisher
            .loan_grid(GridKind::Obstacles, &fake::GRID)
            .expect("loan");
        g.frame_mut().source_frame_id = seq;
        fake::fill_grid(g.data_mut(), seq, false);
        g.send().expect("send never fails or blocks")
    };
    let start = Instant::now();
    loop {
        seq += 1;
        send(seq);
        if rx.recv_timeout(Duration::from_millis(20)).is_ok() {
            break;
        }
        assert!(start.elapsed() < DEADLINE, "child never held its samples");
    }
    child.sigkill();
    // The live subscriber drains what it has; the publisher goes on far past every queue size.
    while live.obstacle_grid.receive().expect("rx").is_some() {}
    for _ in 0..500 {
        seq += 1;
        send(seq);
    }
    let newest = live.obstacle_grid.latest().expect("rx").expect("grid");
    assert_eq!(newest.header().header.source_frame_id, seq);
    drop(newest);
    // A new node cleans the dead subscriber's node up.
    let _again = Client::open(cfg).expect("client");
    assert_eq!(count_nodes(cfg).expect("list").1, 0);
}
