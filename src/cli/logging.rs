//! A minimal structured logger for the `log` facade: one line per record,
//! `ts=<unix seconds> level=<level> target=<module> msg="..."`, on stderr (journald picks it up).
//! The level comes from `MOSTS_LOG` (error, warn, info, debug, trace; default info). When stderr
//! is the journal stream systemd set up (`$JOURNAL_STREAM` names its device and inode), each line
//! starts with the sd-daemon priority prefix (`<3>` error ... `<7>` debug), so
//! `journalctl -p warning` filters by level.

use std::io::Write;
use std::time::{SystemTime, UNIX_EPOCH};

struct LineLogger {
    level: log::LevelFilter,
    journal: bool,
}

/// The sd-daemon(3) priority of a level.
fn journal_priority(level: log::Level) -> u8 {
    match level {
        log::Level::Error => 3,
        log::Level::Warn => 4,
        log::Level::Info => 6,
        log::Level::Debug | log::Level::Trace => 7,
    }
}

/// Whether stderr is the stream named by `$JOURNAL_STREAM` (`<device>:<inode>`).
fn stderr_is_journal() -> bool {
    use std::os::unix::fs::MetadataExt;
    let Ok(var) = std::env::var("JOURNAL_STREAM") else {
        return false;
    };
    let Some((dev, ino)) = var.split_once(':') else {
        return false;
    };
    let (Ok(dev), Ok(ino)) = (dev.parse::<u64>(), ino.parse::<u64>()) else {
        return false;
    };
    std::fs::metadata("/proc/self/fd/2").is_ok_and(|m| m.dev() == dev && m.ino() == ino)
}

impl log::Log for LineLogger {
    fn enabled(&self, metadata: &log::Metadata) -> bool {
        metadata.level() <= self.level
    }

    fn log(&self, record: &log::Record) {
        if !self.enabled(record.metadata()) {
            return;
        }
        let ts = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
        let msg = record.args().to_string().replace('"', "'");
        let mut err = std::io::stderr().lock();
        if self.journal {
            let _ = write!(err, "<{}>", journal_priority(record.level()));
        }
        let _ = writeln!(
            err,
            "ts={ts:.3} level={} target={} msg=\"{msg}\"",
            record.level().as_str().to_ascii_lowercase(),
            record.target()
        );
    }

    fn flush(&self) {}
}

/// Install the logger once; later calls do nothing.
pub fn init() {
    let level = std::env::var("MOSTS_LOG")
        .ok()
        .and_then(|s| s.parse::<log::LevelFilter>().ok())
        .unwrap_or(log::LevelFilter::Info);
    let logger = Box::leak(Box::new(LineLogger {
        level,
        journal: stderr_is_journal(),
    }));
    if log::set_logger(logger).is_ok() {
        log::set_max_level(level);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn priorities_follow_sd_daemon() {
        assert_eq!(journal_priority(log::Level::Error), 3);
        assert_eq!(journal_priority(log::Level::Warn), 4);
        assert_eq!(journal_priority(log::Level::Info), 6);
        assert_eq!(journal_priority(log::Level::Trace), 7);
    }
}
