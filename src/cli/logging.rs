//! A minimal structured logger for the `log` facade: one line per record,
//! `ts=<unix seconds> level=<level> target=<module> msg="..."`, on stderr (journald picks it up).
//! The level comes from `MOSTS_LOG` (error, warn, info, debug, trace; default info).

use std::io::Write;
use std::time::{SystemTime, UNIX_EPOCH};

struct LineLogger {
    level: log::LevelFilter,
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
        let _ = writeln!(
            std::io::stderr().lock(),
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
    let logger = Box::leak(Box::new(LineLogger { level }));
    if log::set_logger(logger).is_ok() {
        log::set_max_level(level);
    }
}
