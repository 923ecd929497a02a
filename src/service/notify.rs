//! The systemd notification protocol (`sd_notify(3)`) without libsystemd: one datagram per message
//! to the Unix socket named by `$NOTIFY_SOCKET` (a path, or `@name` for the abstract namespace).
//!
//! Inputs: the environment systemd sets for `Type=notify` units (`NOTIFY_SOCKET`, and for
//! `WatchdogSec=` units `WATCHDOG_USEC` / `WATCHDOG_PID`). Outputs: `READY=1`, `WATCHDOG=1`,
//! `STATUS=...`, `STOPPING=1` messages. Outside systemd (no `NOTIFY_SOCKET`) every call is a no-op,
//! so the same binary runs by hand and under systemd.

use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::time::Duration;

/// A failure to talk to the service manager. Callers usually log it and carry on: a lost
/// notification must never stop perception.
#[derive(Debug, thiserror::Error)]
pub enum NotifyError {
    /// The socket could not be created or the datagram not sent.
    #[error("sd_notify to {socket}: {source}")]
    Send {
        /// The socket address from `$NOTIFY_SOCKET`.
        socket: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// `$NOTIFY_SOCKET` names an abstract socket, which this platform cannot address.
    #[error("sd_notify: abstract socket {0} is not supported on this platform")]
    Abstract(String),
}

/// Where notifications go.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Target {
    Path(PathBuf),
    Abstract(Vec<u8>),
}

/// A handle on the service manager's notification socket (or a no-op outside systemd).
#[derive(Debug)]
pub struct Notifier {
    target: Option<(Target, String)>,
    socket: Option<UnixDatagram>,
    watchdog: Option<Duration>,
}

impl Notifier {
    /// Read `$NOTIFY_SOCKET`, `$WATCHDOG_USEC` and `$WATCHDOG_PID` from the environment.
    pub fn from_env() -> Self {
        let socket = std::env::var("NOTIFY_SOCKET").ok();
        let usec = std::env::var("WATCHDOG_USEC").ok();
        let pid = std::env::var("WATCHDOG_PID").ok();
        Self::from_vars(
            socket.as_deref(),
            usec.as_deref(),
            pid.as_deref(),
            std::process::id(),
        )
    }

    /// A notifier that never sends anything.
    pub fn disabled() -> Self {
        Self {
            target: None,
            socket: None,
            watchdog: None,
        }
    }

    /// Build from explicit variable values (what [`Notifier::from_env`] reads), for tests.
    pub fn from_vars(
        notify_socket: Option<&str>,
        watchdog_usec: Option<&str>,
        watchdog_pid: Option<&str>,
        own_pid: u32,
    ) -> Self {
        let target = notify_socket.filter(|s| !s.is_empty()).map(|s| {
            let t = match s.strip_prefix('@') {
                Some(name) => Target::Abstract(name.as_bytes().to_vec()),
                None => Target::Path(PathBuf::from(s)),
            };
            (t, s.to_string())
        });
        // systemd sets WATCHDOG_PID to the main PID; a child that inherited the variables must
        // not ping on the parent's behalf.
        let pid_ok = watchdog_pid.is_none_or(|p| p.trim().parse::<u32>().ok() == Some(own_pid));
        let watchdog = watchdog_usec
            .and_then(|u| u.trim().parse::<u64>().ok())
            .filter(|&u| u > 0 && pid_ok)
            .map(Duration::from_micros);
        Self {
            target,
            socket: None,
            watchdog,
        }
    }

    /// Whether a service manager is listening (`$NOTIFY_SOCKET` was set).
    pub fn enabled(&self) -> bool {
        self.target.is_some()
    }

    /// The watchdog period systemd expects pings within (`WatchdogSec=`), if any. Ping at half of it.
    pub fn watchdog_interval(&self) -> Option<Duration> {
        self.watchdog
    }

    /// Send `READY=1` (start-up done: the services exist and the first frame is being processed).
    pub fn ready(&mut self) -> Result<(), NotifyError> {
        self.send("READY=1")
    }

    /// Send `WATCHDOG=1` (the pipeline is alive).
    pub fn watchdog(&mut self) -> Result<(), NotifyError> {
        self.send("WATCHDOG=1")
    }

    /// Send `STATUS=<text>` (shown by `systemctl status`). Newlines are replaced by spaces.
    pub fn status(&mut self, text: &str) -> Result<(), NotifyError> {
        let line: String = text
            .chars()
            .map(|c| if c == '\n' { ' ' } else { c })
            .collect();
        self.send(&format!("STATUS={line}"))
    }

    /// Send `STOPPING=1` (shutdown has begun).
    pub fn stopping(&mut self) -> Result<(), NotifyError> {
        self.send("STOPPING=1")
    }

    /// Send one raw message (newline-separated `KEY=VALUE` assignments).
    pub fn send(&mut self, message: &str) -> Result<(), NotifyError> {
        let Some((target, name)) = &self.target else {
            return Ok(());
        };
        let err = |source| NotifyError::Send {
            socket: name.clone(),
            source,
        };
        if self.socket.is_none() {
            self.socket = Some(UnixDatagram::unbound().map_err(err)?);
        }
        let Some(sock) = &self.socket else {
            return Ok(());
        };
        match target {
            Target::Path(p) => sock.send_to(message.as_bytes(), p).map(|_| ()).map_err(err),
            Target::Abstract(bytes) => send_abstract(sock, bytes, message, name),
        }
    }
}

#[cfg(any(target_os = "linux", target_os = "android"))]
fn send_abstract(
    sock: &UnixDatagram,
    name: &[u8],
    message: &str,
    display: &str,
) -> Result<(), NotifyError> {
    use std::os::linux::net::SocketAddrExt;
    let err = |source| NotifyError::Send {
        socket: display.to_string(),
        source,
    };
    let addr = std::os::unix::net::SocketAddr::from_abstract_name(name).map_err(err)?;
    sock.send_to_addr(message.as_bytes(), &addr)
        .map(|_| ())
        .map_err(err)
}

#[cfg(not(any(target_os = "linux", target_os = "android")))]
fn send_abstract(
    _sock: &UnixDatagram,
    _name: &[u8],
    _message: &str,
    display: &str,
) -> Result<(), NotifyError> {
    Err(NotifyError::Abstract(display.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disabled_outside_systemd() {
        let mut n = Notifier::from_vars(None, None, None, 1);
        assert!(!n.enabled());
        assert!(n.ready().is_ok());
        assert_eq!(n.watchdog_interval(), None);
    }

    #[test]
    fn watchdog_only_for_the_main_pid() {
        let n = Notifier::from_vars(Some("/x"), Some("2000000"), Some("42"), 42);
        assert_eq!(n.watchdog_interval(), Some(Duration::from_secs(2)));
        let n = Notifier::from_vars(Some("/x"), Some("2000000"), Some("43"), 42);
        assert_eq!(n.watchdog_interval(), None);
        let n = Notifier::from_vars(Some("/x"), Some("junk"), None, 42);
        assert_eq!(n.watchdog_interval(), None);
    }

    #[test]
    fn messages_reach_a_path_socket() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("notify.sock");
        let server = UnixDatagram::bind(&path).expect("bind");
        let mut n = Notifier::from_vars(path.to_str(), None, None, 1);
        n.ready().expect("ready");
        n.status("fps 30\nok").expect("status");
        let mut buf = [0u8; 256];
        let k = server.recv(&mut buf).expect("recv");
        assert_eq!(&buf[..k], b"READY=1");
        let k = server.recv(&mut buf).expect("recv");
        assert_eq!(&buf[..k], b"STATUS=fps 30 ok");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn messages_reach_an_abstract_socket() {
        use std::os::linux::net::SocketAddrExt;
        let name = format!("mosts-test-{}", std::process::id());
        let addr =
            std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).expect("addr");
        let server = UnixDatagram::bind_addr(&addr).expect("bind");
        let mut n = Notifier::from_vars(Some(&format!("@{name}")), None, None, 1);
        n.watchdog().expect("watchdog");
        let mut buf = [0u8; 64];
        let k = server.recv(&mut buf).expect("recv");
        assert_eq!(&buf[..k], b"WATCHDOG=1");
    }
}
