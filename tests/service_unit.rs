//! The deployment files agree with each other and with the code: `deploy/mosts.service` runs
//! `mosts run --config /etc/mosts/mosts.toml` as `Type=notify` with a watchdog, keeps `/dev/shm`
//! shared, and its `RuntimeDirectory=` is the `publish.root_path` that `deploy/install.sh` writes
//! into that config (and that `deploy/mosts.tmpfiles` creates). `systemd-analyze verify` checks the
//! unit where systemd is installed. The camera driver units (`deploy/mosts-camera-*.service`)
//! start before the service, as its user, on its runtime directory and configuration.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use mosts::config::Config;

fn deploy(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("deploy")
        .join(name)
}

/// `Key=value` lines of a unit file, per key in order (repeated keys accumulate), with the
/// section prefixed: `Service.Type`.
fn unit_keys(text: &str) -> HashMap<String, Vec<String>> {
    let mut out: HashMap<String, Vec<String>> = HashMap::new();
    let mut section = String::new();
    for line in text.lines().map(str::trim) {
        if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
            continue;
        }
        if let Some(s) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = s.to_string();
            continue;
        }
        let (k, v) = line.split_once('=').expect("Key=value line");
        out.entry(format!("{section}.{k}"))
            .or_default()
            .push(v.to_string());
    }
    out
}

fn unit() -> HashMap<String, Vec<String>> {
    unit_keys(&std::fs::read_to_string(deploy("mosts.service")).expect("read unit"))
}

fn one<'a>(u: &'a HashMap<String, Vec<String>>, key: &str) -> &'a str {
    match u.get(key).map(Vec::as_slice) {
        Some([v]) => v,
        other => panic!("{key}: expected one value, got {other:?}"),
    }
}

#[test]
fn unit_is_a_notify_service_with_watchdog_and_restart() {
    let u = unit();
    assert_eq!(one(&u, "Service.Type"), "notify");
    assert_eq!(one(&u, "Service.NotifyAccess"), "main");
    assert_eq!(
        one(&u, "Service.ExecStart"),
        "/usr/local/bin/mosts run --config /etc/mosts/mosts.toml"
    );
    let wd = one(&u, "Service.WatchdogSec");
    let secs: f64 = wd
        .trim_end_matches('s')
        .parse()
        .expect("WatchdogSec in seconds");
    assert!((1.0..=30.0).contains(&secs), "WatchdogSec={wd}");
    assert_eq!(one(&u, "Service.Restart"), "on-failure");
    assert!(u.contains_key("Service.RestartSec"));
    assert!(u.contains_key("Unit.StartLimitIntervalSec") && u.contains_key("Unit.StartLimitBurst"));
    assert_eq!(one(&u, "Service.User"), "mosts");
    assert_eq!(one(&u, "Service.Group"), "mosts");
    assert_eq!(one(&u, "Install.WantedBy"), "multi-user.target");
}

#[test]
fn unit_keeps_dev_shm_shared_and_sandboxes_the_rest() {
    let u = unit();
    for key in [
        "PrivateDevices",
        "PrivateIPC",
        "DynamicUser",
        "PrivateUsers",
    ] {
        assert!(
            !u.contains_key(&format!("Service.{key}")),
            "{key}= hides /dev/shm or changes the user planners must share"
        );
    }
    assert_eq!(one(&u, "Service.RemoveIPC"), "no");
    assert_eq!(one(&u, "Service.ReadWritePaths"), "/dev/shm");
    for key in ["InaccessiblePaths", "TemporaryFileSystem", "ReadOnlyPaths"] {
        for v in u.get(&format!("Service.{key}")).into_iter().flatten() {
            assert!(!v.contains("/dev"), "{key}={v} touches /dev");
        }
    }
    for (key, want) in [
        ("ProtectSystem", "strict"),
        ("ProtectHome", "yes"),
        ("PrivateTmp", "yes"),
        ("NoNewPrivileges", "yes"),
        ("CapabilityBoundingSet", ""),
        ("ProtectKernelTunables", "yes"),
        ("ProtectKernelModules", "yes"),
        ("ProtectKernelLogs", "yes"),
        ("RestrictAddressFamilies", "AF_UNIX"),
        ("MemoryDenyWriteExecute", "yes"),
        ("LockPersonality", "yes"),
        ("RestrictRealtime", "yes"),
    ] {
        assert_eq!(one(&u, &format!("Service.{key}")), want, "{key}");
    }
    let filters = &u["Service.SystemCallFilter"];
    assert_eq!(filters[0], "@system-service");
}

#[test]
fn runtime_directory_is_the_configured_root_path() {
    let u = unit();
    let dir = one(&u, "Service.RuntimeDirectory");
    let root = format!("/run/{dir}");
    assert_eq!(one(&u, "Service.RuntimeDirectoryPreserve"), "yes");
    let tmpfiles = std::fs::read_to_string(deploy("mosts.tmpfiles")).expect("tmpfiles");
    assert!(
        tmpfiles
            .lines()
            .any(|l| l.split_whitespace().take(2).eq(["d", root.as_str()])),
        "mosts.tmpfiles does not create {root}"
    );
    // What install.sh writes to /etc/mosts/mosts.toml: the defaults, with that root.
    let dest = tempfile::tempdir().expect("tempdir");
    let out = Command::new("bash")
        .arg(deploy("install.sh"))
        .arg("--binary")
        .arg(env!("CARGO_BIN_EXE_mosts"))
        .arg("--destdir")
        .arg(dest.path())
        .output()
        .expect("install.sh runs");
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let cfg = Config::load(&dest.path().join("etc/mosts/mosts.toml")).expect("installed config");
    assert_eq!(cfg.publish.root_path, root);
    let mut want = Config::default();
    want.publish.root_path = root.clone();
    assert_eq!(
        cfg, want,
        "the installed config differs from the defaults beyond root_path"
    );
    for f in [
        "usr/local/bin/mosts",
        "etc/systemd/system/mosts.service",
        "etc/sysusers.d/mosts.conf",
        "etc/tmpfiles.d/mosts.conf",
        "usr/local/share/doc/mosts/README.md",
    ] {
        assert!(
            dest.path().join(f).is_file(),
            "install.sh did not install {f}"
        );
    }
}

#[test]
fn systemd_analyze_verify_accepts_the_unit() {
    let ok = Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        println!("SKIP service_unit: systemd-analyze is not installed");
        return;
    }
    // verify wants ExecStart's binary to exist: point it at the one cargo built.
    let dir = tempfile::tempdir().expect("tempdir");
    let text = std::fs::read_to_string(deploy("mosts.service")).expect("read unit");
    let text = text.replace("/usr/local/bin/mosts", env!("CARGO_BIN_EXE_mosts"));
    let path: &Path = &dir.path().join("mosts.service");
    std::fs::write(path, text).expect("write unit");
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(path)
        .output()
        .expect("systemd-analyze runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Unknown or misspelt keys are only warnings ("Unknown key name ..."): fail on any output
    // about this unit.
    let ours: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("mosts.service"))
        .collect();
    assert!(
        out.status.success() && ours.is_empty(),
        "systemd-analyze verify: {stderr}"
    );
}

#[test]
fn camera_units_start_before_the_service_as_its_user_on_its_root() {
    let service = unit();
    for driver in ["realsense", "openni2"] {
        let name = format!("mosts-camera-{driver}.service");
        let text = std::fs::read_to_string(deploy(&name)).expect("read camera unit");
        let u = unit_keys(&text);
        assert_eq!(one(&u, "Unit.Before"), "mosts.service", "{name}");
        assert_eq!(one(&u, "Service.Type"), "notify", "{name}");
        assert_eq!(
            one(&u, "Service.ExecStart"),
            format!("/usr/local/bin/mosts-camera-{driver} --config /etc/mosts/mosts.toml"),
            "{name}: the service's config, so prefix, root and queues agree"
        );
        for key in [
            "Service.User",
            "Service.Group",
            "Service.RuntimeDirectory",
            "Service.RuntimeDirectoryPreserve",
            "Service.RemoveIPC",
        ] {
            assert_eq!(one(&u, key), one(&service, key), "{name}: {key}");
        }
        assert_eq!(one(&u, "Install.WantedBy"), "multi-user.target");
        // /dev/shm shared with the service and planners.
        assert!(!u.contains_key("Service.PrivateIPC") && !u.contains_key("Service.PrivateDevices"));
        assert_eq!(one(&u, "Service.ReadWritePaths"), "/dev/shm");

        if Command::new("systemd-analyze")
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
        {
            // verify wants ExecStart's binary to exist; the driver is built only with its
            // feature, so any built binary stands in.
            let dir = tempfile::tempdir().expect("tempdir");
            let text = text.replace(
                &format!("/usr/local/bin/mosts-camera-{driver}"),
                env!("CARGO_BIN_EXE_mosts"),
            );
            let path = dir.path().join(&name);
            std::fs::write(&path, text).expect("write unit");
            let out = Command::new("systemd-analyze")
                .arg("verify")
                .arg(&path)
                .output()
                .expect("systemd-analyze runs");
            let stderr = String::from_utf8_lossy(&out.stderr);
            let ours: Vec<&str> = stderr.lines().filter(|l| l.contains(&name)).collect();
            assert!(
                out.status.success() && ours.is_empty(),
                "systemd-analyze verify {name}: {stderr}"
            );
        } else {
            println!("SKIP systemd-analyze verify of {name}: not installed");
        }
    }
}
