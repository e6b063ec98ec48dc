//! Progress of long work (`train`, `eval`, `stream`, `gen-data`) on stderr: one indicatif bar
//! redrawn in place when stderr is a terminal (position, rate, ETA and a message such as the
//! current loss), otherwise one plain line each time another 10 % of the work is done and at
//! the end, so that a CI log or `make benchmark`'s log gets about ten lines a job. Under torchrun
//! only rank 0 shows it. Plain lines read
//! `train: step 4/40 (10%) loss 1.2345 · 0.52 steps/s, eta 1m09s`.
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::Instant;

/// How progress is shown.
enum View {
    Bar(indicatif::ProgressBar),
    Lines(Mutex<Lines>),
    Off,
}

/// The state behind the plain lines.
struct Lines {
    pos: u64,
    msg: String,
    /// the decile of the work the last line reported (0 to 10)
    decile: u64,
    /// the position the last line reported
    printed: u64,
}

/// A progress display over `total` units of work (steps, samples, frames).
pub struct Progress {
    what: String,
    unit: &'static str,
    total: u64,
    start_pos: u64,
    start: Instant,
    view: View,
}

/// Whether this process is rank 0 of a torchrun job, or not part of one (`RANK` unset).
pub fn lead_process() -> bool {
    std::env::var("RANK").ok().is_none_or(|r| r.trim() == "0")
}

/// The deciles of `total` done at `pos` (0 to 10); 10 when there is no work.
pub fn deciles(pos: u64, total: u64) -> u64 {
    match total {
        0 => 10,
        t => (pos.min(t) * 10) / t,
    }
}

fn fmt_secs(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else {
        format!("{}m{:02}s", s / 60, s % 60)
    }
}

impl Progress {
    /// `what` names the job (`train`, `eval`), `unit` one unit of work (`step`); the work runs
    /// from `start_pos` (a resumed run's step) to `total`. Nothing is shown unless `show`, and
    /// nothing on ranks other than 0.
    pub fn new(what: &str, unit: &'static str, start_pos: u64, total: u64, show: bool) -> Self {
        let view = match (show && lead_process(), std::io::stderr().is_terminal()) {
            (false, _) => View::Off,
            (true, true) => View::Bar(bar(what, unit, start_pos, total)),
            (true, false) => View::Lines(Mutex::new(Lines {
                pos: start_pos,
                msg: String::new(),
                decile: deciles(start_pos, total),
                printed: start_pos,
            })),
        };
        Self {
            what: what.to_string(),
            unit,
            total,
            start_pos,
            start: Instant::now(),
            view,
        }
    }

    /// A display that shows nothing (library callers inside a job that has its own).
    pub fn hidden() -> Self {
        Self::new("", "unit", 0, 0, false)
    }

    /// Work done up to `pos`, with the message shown beside it (e.g. the current loss).
    pub fn set(&self, pos: u64, msg: &str) {
        match &self.view {
            View::Bar(b) => {
                b.set_position(pos);
                b.set_message(msg.to_string());
            }
            View::Lines(l) => self.lines(l, |s| {
                s.pos = pos;
                s.msg = msg.to_string();
            }),
            View::Off => {}
        }
    }

    /// The message shown beside the position from now on (printed with the next line).
    pub fn message(&self, msg: &str) {
        match &self.view {
            View::Bar(b) => b.set_message(msg.to_string()),
            View::Lines(l) => self.lines(l, |s| s.msg = msg.to_string()),
            View::Off => {}
        }
    }

    /// `n` more units done (callable from several threads).
    pub fn inc(&self, n: u64) {
        match &self.view {
            View::Bar(b) => b.inc(n),
            View::Lines(l) => self.lines(l, |s| s.pos += n),
            View::Off => {}
        }
    }

    /// Applies `change` and prints a line when it completes another 10 %.
    fn lines(&self, l: &Mutex<Lines>, change: impl FnOnce(&mut Lines)) {
        // a poisoned lock only means another thread panicked while printing: keep going
        let mut s = l.lock().unwrap_or_else(|e| e.into_inner());
        change(&mut s);
        let t = deciles(s.pos, self.total);
        if t > s.decile {
            s.decile = t;
            s.printed = s.pos;
            eprintln!("{}", self.line(s.pos, &s.msg));
        }
    }

    /// The plain line at `pos`.
    fn line(&self, pos: u64, msg: &str) -> String {
        let done = pos.saturating_sub(self.start_pos) as f64;
        let secs = self.start.elapsed().as_secs_f64();
        let rate = done / secs.max(1e-9);
        let left = self.total.saturating_sub(pos) as f64;
        let eta = match done > 0.0 {
            true => fmt_secs(left / rate),
            false => "?".into(),
        };
        let pct = (pos.min(self.total) * 100)
            .checked_div(self.total)
            .unwrap_or(100);
        let sep = if msg.is_empty() { "" } else { " · " };
        format!(
            "{}: {} {pos}/{} ({pct}%) {msg}{sep}{rate:.2} {}s/s, elapsed {}, eta {eta}",
            self.what,
            self.unit,
            self.total,
            self.unit,
            fmt_secs(secs)
        )
    }

    /// A message line above the bar (or on its own line without one).
    pub fn println(&self, msg: &str) {
        match &self.view {
            View::Bar(b) => b.println(msg),
            _ => eprintln!("{msg}"),
        }
    }

    /// The end: the bar stays at its last state; a plain display prints the last position if
    /// no line has reported it yet (work that stopped short of its total).
    pub fn finish(&self) {
        match &self.view {
            View::Bar(b) => b.finish(),
            View::Lines(l) => {
                let mut s = l.lock().unwrap_or_else(|e| e.into_inner());
                if s.pos > s.printed {
                    s.printed = s.pos;
                    eprintln!("{}", self.line(s.pos, &s.msg));
                }
            }
            View::Off => {}
        }
    }
}

fn bar(what: &str, unit: &str, start_pos: u64, total: u64) -> indicatif::ProgressBar {
    let b = indicatif::ProgressBar::new(total);
    let template = format!(
        "{what}: {{percent:>3}}% {{wide_bar}} {{pos}}/{{len}} {unit}s [{{elapsed}}<{{eta}}, {{per_sec}}] {{msg}}"
    );
    b.set_style(
        indicatif::ProgressStyle::with_template(&template)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    b.set_position(start_pos);
    // the ETA counts from here, not from step 0 of a resumed run
    b.reset_eta();
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deciles_of_the_work() {
        assert_eq!(deciles(0, 40), 0);
        assert_eq!(deciles(3, 40), 0);
        assert_eq!(deciles(4, 40), 1);
        assert_eq!(deciles(39, 40), 9);
        assert_eq!(deciles(40, 40), 10);
        assert_eq!(deciles(50, 40), 10);
        assert_eq!(deciles(0, 0), 10);
        // 31 samples in batches of 2: a line at 4, 8, 10, 14, 16, 20, 22, 26, 28, 31
        let lines: Vec<u64> = (1..=16)
            .map(|b| (2 * b).min(31))
            .scan(0, |seen, p| {
                let t = deciles(p, 31);
                let new = t > *seen;
                *seen = t;
                Some(new.then_some(p))
            })
            .flatten()
            .collect();
        assert_eq!(lines, [4, 8, 10, 14, 16, 20, 22, 26, 28, 31]);
    }

    #[test]
    fn plain_line_reads_position_share_and_rate() {
        let p = Progress::new("train", "step", 0, 40, false);
        let l = p.line(4, "loss 1.0000");
        assert!(
            l.starts_with("train: step 4/40 (10%) loss 1.0000 · "),
            "{l}"
        );
        assert!(
            l.contains(" steps/s, elapsed ") && l.contains(", eta "),
            "{l}"
        );
        assert!(p.line(0, "").contains("eta ?"));
        assert_eq!(fmt_secs(3725.0), "1h02m");
        assert_eq!(fmt_secs(69.4), "1m09s");
    }
}
