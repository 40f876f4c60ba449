//! systemd's notify protocol (Type=notify, WatchdogSec): datagrams to $NOTIFY_SOCKET. Does
//! nothing when not started by systemd.

use std::time::Duration;

/// Where notifications go and how often the watchdog wants to hear from the service: from
/// systemd's environment (`from_env`), or given (tests).
#[derive(Clone, Debug, Default)]
pub struct Notifier {
    socket: Option<String>,
    watchdog: Option<Duration>,
}

impl Notifier {
    /// $NOTIFY_SOCKET and $WATCHDOG_USEC, as systemd sets them.
    pub fn from_env() -> Self {
        Self {
            socket: std::env::var_os("NOTIFY_SOCKET").map(|p| p.to_string_lossy().into_owned()),
            watchdog: std::env::var("WATCHDOG_USEC")
                .ok()
                .and_then(|v| v.parse::<u64>().ok())
                .map(Duration::from_micros),
        }
    }

    /// Notifications to `socket`; a watchdog interval of `watchdog`, if any.
    pub fn new(socket: impl Into<String>, watchdog: Option<Duration>) -> Self {
        Self {
            socket: Some(socket.into()),
            watchdog,
        }
    }

    /// Half the watchdog interval systemd asked for, if it asked.
    pub fn watchdog_period(&self) -> Option<Duration> {
        self.watchdog.map(|w| w / 2)
    }

    /// Sends `state` (e.g. `READY=1`, `WATCHDOG=1`, `STOPPING=1`, `STATUS=...`).
    pub fn notify(&self, state: &str) {
        #[cfg(unix)]
        {
            let Some(p) = &self.socket else {
                return;
            };
            let Ok(sock) = std::os::unix::net::UnixDatagram::unbound() else {
                return;
            };
            let r = if let Some(abs) = p.strip_prefix('@') {
                abstract_send(&sock, abs, state)
            } else {
                sock.send_to(state.as_bytes(), p).map(|_| ())
            };
            if let Err(e) = r {
                tracing::warn!("sd_notify `{state}`: {e}");
            }
        }
        #[cfg(not(unix))]
        let _ = state;
    }
}

#[cfg(target_os = "linux")]
fn abstract_send(
    sock: &std::os::unix::net::UnixDatagram,
    name: &str,
    state: &str,
) -> std::io::Result<()> {
    use std::os::linux::net::SocketAddrExt;
    let addr = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes())?;
    sock.send_to_addr(state.as_bytes(), &addr).map(|_| ())
}

#[cfg(all(unix, not(target_os = "linux")))]
fn abstract_send(_: &std::os::unix::net::UnixDatagram, _: &str, _: &str) -> std::io::Result<()> {
    Err(std::io::Error::other("abstract sockets need Linux"))
}

#[cfg(test)]
mod tests {
    #[test]
    fn notifies_a_listening_socket() {
        let dir = std::env::temp_dir().join(format!("hydra-notify-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let path = dir.join("notify.sock");
        let _ = std::fs::remove_file(&path);
        let rx = std::os::unix::net::UnixDatagram::bind(&path).unwrap();
        let n = super::Notifier::new(path.display().to_string(), None);
        n.notify("READY=1");
        let mut buf = [0u8; 64];
        let n = rx.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"READY=1");
        drop(rx);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
