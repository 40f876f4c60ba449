//! Who may talk to the daemon: over TCP with user/password and over mutual TLS, a peer that
//! is not authenticated cannot connect, one that is may trigger or read the status only as
//! `[daemon.operators]` allows; nothing moves on a request nobody may make.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::util::*;
use drivers::ros_zenoh::{Node, ZenohSettings};
use hydra::daemon::operators::Operators;
use hydra::daemon::systemd::Notifier;
use hydra::daemon::{Policy, Status};

type Log = Arc<Mutex<Vec<Status>>>;

fn free_port() -> u16 {
    super::zenoh::free_port()
}

/// A peer of the operators' endpoint.
fn peer(
    endpoint: &str,
    tls: Option<serde_json::Value>,
    auth: Option<serde_json::Value>,
) -> ZenohSettings {
    ZenohSettings {
        mode: "client".into(),
        connect: vec![endpoint.to_string()],
        tls,
        auth,
        ..Default::default()
    }
}

fn login(user: &str, password: &str) -> Option<serde_json::Value> {
    Some(serde_json::json!({"usrpwd": {"user": user, "password": password}}))
}

/// What a peer achieved: opened a session, read the status, had its request heard.
#[derive(Debug, PartialEq)]
struct Reach {
    connected: bool,
    status: bool,
    heard: bool,
}

/// For a few seconds: read the status and put requests as `settings`; was either served?
async fn try_peer(settings: &ZenohSettings, trigger: &str, status: &str, log: &Log) -> Reach {
    let requests = |l: &Log| l.lock().unwrap().last().map_or(0, |s| s.requests);
    let before = requests(log);
    let node =
        match tokio::time::timeout(Duration::from_secs(8), Node::open(settings, "peer")).await {
            Ok(Ok(n)) => n,
            other => {
                let why = match other {
                    Ok(Err(e)) => e.to_string(),
                    _ => "timed out".into(),
                };
                eprintln!("  not connected: {why}");
                return Reach {
                    connected: false,
                    status: false,
                    heard: false,
                };
            }
        };
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut read = false;
    let end = Instant::now() + Duration::from_secs(4);
    while Instant::now() < end {
        let _ = node.put_key(trigger, b"now".to_vec()).await;
        if let Ok(b) = node.get_key(status, Duration::from_millis(500)).await {
            read |= serde_json::from_slice::<Status>(&b).is_ok();
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let heard = requests(log) > before;
    Reach {
        connected: true,
        status: read,
        heard,
    }
}

/// A daemon watching a served sim cell (motion forbidden, on request), with `operators`.
async fn daemon_with(
    name: &str,
    operators: Operators,
) -> (
    hydra::cell::SimNode,
    Config,
    tokio::task::JoinHandle<Result<(), hydra::HydraError>>,
    tokio::sync::watch::Sender<bool>,
    Log,
) {
    let dir = tmp(name);
    let port = free_port();
    let mut cfg = sim_config();
    cfg.session.output_dir = dir.clone();
    cfg.session.motion_enabled = false;
    cfg.daemon.policy = Policy::OnRequest;
    cfg.daemon.operators = Some(operators);
    let sim = hydra::cell::sim_node::start(
        &hydra::commands::sim_cell(&cfg),
        &ZenohSettings::loopback(port, true),
        21,
    )
    .await
    .unwrap();
    cfg.zenoh = ZenohSettings::loopback(port, false);
    let (tx, rx) = tokio::sync::watch::channel(false);
    let log: Log = Arc::new(Mutex::new(Vec::new()));
    let l = log.clone();
    let c = cfg.clone();
    let h = tokio::spawn(async move {
        let sections = hydra::commands::daemon::sections(&c);
        hydra::daemon::run(&sections, &c.zenoh, 0, &Notifier::default(), rx, move |s| {
            l.lock().unwrap().push(s.clone())
        })
        .await
    });
    // Up once it has said something.
    let end = Instant::now() + Duration::from_secs(30);
    while log.lock().unwrap().is_empty() {
        assert!(Instant::now() < end, "the daemon did not start");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    (sim, cfg, h, tx, log)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_tcp_only_logged_in_operators_reach_the_daemon_as_allowed() {
    let dir = tmp("operators-tcp");
    let users = dir.join("users.txt");
    std::fs::write(&users, "alice:wonderland\nbob:builder\n").unwrap();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let ops = Operators {
        listen: vec![endpoint.clone()],
        tls: None,
        users: Some(users),
        trigger: vec!["alice".into()],
        status: vec!["bob".into()],
    };
    let (sim, cfg, h, tx, log) = daemon_with("daemon-operators-tcp", ops).await;
    let (trigger, status) = (
        cfg.daemon.trigger_key.clone(),
        cfg.daemon.status_key.clone(),
    );
    let before = sim.robot.true_joint_values();
    let cases = [
        ("nobody", peer(&endpoint, None, None)),
        (
            "a wrong password",
            peer(&endpoint, None, login("alice", "guess")),
        ),
        (
            "an unknown user",
            peer(&endpoint, None, login("eve", "wonderland")),
        ),
        (
            "bob (status only)",
            peer(&endpoint, None, login("bob", "builder")),
        ),
        (
            "alice (trigger)",
            peer(&endpoint, None, login("alice", "wonderland")),
        ),
    ];
    let mut got = Vec::new();
    for (who, s) in &cases {
        let r = try_peer(s, &trigger, &status, &log).await;
        eprintln!("tcp, {who}: {r:?}");
        got.push(r);
    }
    for r in &got[..3] {
        assert!(!r.status && !r.heard, "{got:?}");
    }
    assert!(got[3].status && !got[3].heard, "bob: {:?}", got[3]);
    assert!(got[4].status && got[4].heard, "alice: {:?}", got[4]);
    // The cell's own network, where anyone on it may put, is not listened to for requests.
    let r = try_peer(&cfg.zenoh, &trigger, &status, &log).await;
    eprintln!("tcp, a peer of the cell's network: {r:?}");
    assert!(!r.heard && !r.status, "{r:?}");
    assert_eq!(before, sim.robot.true_joint_values(), "motion is forbidden");
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

/// A CA, a server certificate for `localhost`, and client certificates; and one client
/// certificate from a CA the daemon does not trust.
fn certificates(dir: &Path) {
    let run = |args: &[&str]| {
        let o = Command::new("openssl")
            .args(args)
            .current_dir(dir)
            .output()
            .expect("openssl (the CI installs it)");
        assert!(
            o.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    for ca in ["ca", "rogue"] {
        run(&[
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "2",
            "-subj",
            &format!("/CN={ca}"),
            "-keyout",
            &format!("{ca}.key"),
            "-out",
            &format!("{ca}.pem"),
        ]);
    }
    // X.509 v3 (webpki takes nothing older): the server named localhost, clients for clients.
    std::fs::write(
        dir.join("server.ext"),
        "basicConstraints=CA:FALSE\nsubjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("client.ext"),
        "basicConstraints=CA:FALSE\nextendedKeyUsage=clientAuth\n",
    )
    .unwrap();
    for (name, ca) in [
        ("server", "ca"),
        ("alice", "ca"),
        ("bob", "ca"),
        ("mallory", "rogue"),
    ] {
        let cn = if name == "server" { "localhost" } else { name };
        run(&[
            "req",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-subj",
            &format!("/CN={cn}"),
            "-keyout",
            &format!("{name}.key"),
            "-out",
            &format!("{name}.csr"),
        ]);
        let mut args = vec![
            "x509",
            "-req",
            "-in",
            &format!("{name}.csr"),
            "-CA",
            &format!("{ca}.pem"),
            "-CAkey",
            &format!("{ca}.key"),
            "-CAcreateserial",
            "-days",
            "2",
            "-out",
            &format!("{name}.pem"),
        ]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>();
        let ext = if name == "server" {
            "server.ext"
        } else {
            "client.ext"
        };
        args.extend(["-extfile".into(), ext.into()]);
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        run(&a);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_mutual_tls_only_certified_operators_reach_the_daemon_as_allowed() {
    let dir = tmp("operators-tls");
    certificates(&dir);
    let f = |n: &str| dir.join(n).display().to_string();
    let port = free_port();
    let endpoint = format!("tls/localhost:{port}");
    let ops = Operators {
        listen: vec![endpoint.clone()],
        tls: Some(serde_json::json!({
            "root_ca_certificate": f("ca.pem"),
            "listen_certificate": f("server.pem"),
            "listen_private_key": f("server.key"),
            "enable_mtls": true,
        })),
        users: None,
        trigger: vec!["alice".into()],
        status: vec!["bob".into()],
    };
    let (sim, cfg, h, tx, log) = daemon_with("daemon-operators-tls", ops).await;
    let (trigger, status) = (
        cfg.daemon.trigger_key.clone(),
        cfg.daemon.status_key.clone(),
    );
    let before = sim.robot.true_joint_values();
    let client = |who: Option<&str>| {
        let mut t = serde_json::json!({"root_ca_certificate": f("ca.pem"), "enable_mtls": true});
        if let Some(w) = who {
            t["connect_certificate"] = f(&format!("{w}.pem")).into();
            t["connect_private_key"] = f(&format!("{w}.key")).into();
        }
        peer(&endpoint, Some(t), None)
    };
    let cases = [
        ("no certificate", client(None)),
        (
            "a certificate the daemon does not trust",
            client(Some("mallory")),
        ),
        ("bob (status only)", client(Some("bob"))),
        ("alice (trigger)", client(Some("alice"))),
    ];
    let mut got = Vec::new();
    for (who, s) in &cases {
        let r = try_peer(s, &trigger, &status, &log).await;
        eprintln!("tls, {who}: {r:?}");
        got.push(r);
    }
    for r in &got[..2] {
        assert!(!r.status && !r.heard, "{got:?}");
    }
    assert!(got[2].status && !got[2].heard, "bob: {:?}", got[2]);
    assert!(got[3].status && got[3].heard, "alice: {:?}", got[3]);
    assert_eq!(before, sim.robot.true_joint_values(), "motion is forbidden");
    tx.send(true).unwrap();
    h.await.unwrap().unwrap();
}

#[test]
fn operators_must_authenticate_and_allow_someone() {
    let base =
        "[robot]\nurdf = \"x.urdf\"\n[daemon.operators]\nlisten = [\"tcp/127.0.0.1:7448\"]\n";
    let e = Config::from_str(
        &format!("{base}trigger = [\"alice\"]\n"),
        Path::new("/c.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("authenticate"), "{e}");
    let e = Config::from_str(&format!("{base}users = \"u.txt\"\n"), Path::new("/c.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("allows nobody"), "{e}");
    let c = Config::from_str(
        &format!("{base}users = \"u.txt\"\ntrigger = [\"alice\"]\n"),
        Path::new("/etc/hydra/c.toml"),
    )
    .unwrap();
    let o = c.daemon.operators.unwrap();
    assert_eq!(o.users.unwrap(), Path::new("/etc/hydra/u.txt"));
}
