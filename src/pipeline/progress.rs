//! Progress reporting: an indicatif bar when stderr is a terminal, plain log lines (at most
//! one per 10 % or per 5 s) when it is not, e.g. under Slurm or Kubernetes.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// Receives progress in units of work (images).
pub trait Progress {
    fn start(&mut self, what: &str, total: u64);
    fn advance(&mut self, n: u64);
    fn finish(&mut self);
}

/// Reports nothing.
pub struct Silent;

impl Progress for Silent {
    fn start(&mut self, _: &str, _: u64) {}
    fn advance(&mut self, _: u64) {}
    fn finish(&mut self) {}
}

struct Bar(Option<indicatif::ProgressBar>);

impl Progress for Bar {
    fn start(&mut self, what: &str, total: u64) {
        let bar = indicatif::ProgressBar::new(total);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg:>10} [{bar:40}] {pos}/{len} images ({elapsed}, eta {eta})",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_message(what.to_string());
        self.0 = Some(bar);
    }
    fn advance(&mut self, n: u64) {
        if let Some(b) = &self.0 {
            b.inc(n);
        }
    }
    fn finish(&mut self) {
        if let Some(b) = self.0.take() {
            b.finish_and_clear();
        }
    }
}

struct Lines {
    what: String,
    total: u64,
    done: u64,
    next_pct: u64,
    last: Instant,
    start: Instant,
}

impl Progress for Lines {
    fn start(&mut self, what: &str, total: u64) {
        self.what = what.into();
        self.total = total;
        self.done = 0;
        self.next_pct = 10;
        self.start = Instant::now();
        self.last = self.start;
        eprintln!("{}: {} images", self.what, total);
    }
    fn advance(&mut self, n: u64) {
        self.done += n;
        let pct = self.done * 100 / self.total.max(1);
        if pct >= self.next_pct || self.last.elapsed() > Duration::from_secs(5) {
            eprintln!(
                "{}: {}/{} images ({pct}%, {:.1} s)",
                self.what,
                self.done,
                self.total,
                self.start.elapsed().as_secs_f32()
            );
            self.next_pct = (pct / 10 + 1) * 10;
            self.last = Instant::now();
        }
    }
    fn finish(&mut self) {}
}

/// The reporter for this process: silent when `quiet`, a bar on a terminal, else log lines.
pub fn reporter(quiet: bool) -> Box<dyn Progress> {
    if quiet {
        Box::new(Silent)
    } else if std::io::stderr().is_terminal() {
        Box::new(Bar(None))
    } else {
        Box::new(Lines {
            what: String::new(),
            total: 0,
            done: 0,
            next_pct: 10,
            last: Instant::now(),
            start: Instant::now(),
        })
    }
}
