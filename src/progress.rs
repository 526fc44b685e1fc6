//! Progress from inside long stages, to whoever shows it: the terminal by
//! default, the pipeline's progress bar while it runs a job (so a bar is not
//! torn by stray lines and its ETA moves within a long render).

use std::sync::Mutex;

/// What a stage reports.
#[derive(Debug, Clone, Copy)]
pub enum Event<'a> {
    /// A line for a person ("[fit 2/7] T03: 850 frames …").
    Line(&'a str),
    /// The share of the current stage that is done, 0–1.
    Fraction(f64),
}

type Sink = Box<dyn Fn(Event) + Send>;

static SINK: Mutex<Option<Sink>> = Mutex::new(None);

fn emit(e: Event) {
    let guard = SINK.lock().unwrap_or_else(|p| p.into_inner());
    match (&*guard, e) {
        (Some(f), e) => f(e),
        (None, Event::Line(s)) => eprintln!("{s}"),
        (None, Event::Fraction(_)) => {}
    }
}

/// Reports a line.
pub fn line(msg: &str) {
    emit(Event::Line(msg));
}

/// Reports that `done` of `total` units of the current stage are finished.
pub fn fraction(done: usize, total: usize) {
    if total > 0 {
        emit(Event::Fraction((done as f64 / total as f64).clamp(0.0, 1.0)));
    }
}

/// Runs `f` with progress going to `sink`, then restores the terminal.
pub fn with_sink<R>(sink: impl Fn(Event) + Send + 'static, f: impl FnOnce() -> R) -> R {
    *SINK.lock().unwrap_or_else(|p| p.into_inner()) = Some(Box::new(sink));
    struct Restore;
    impl Drop for Restore {
        fn drop(&mut self) {
            *SINK.lock().unwrap_or_else(|p| p.into_inner()) = None;
        }
    }
    let _restore = Restore;
    f()
}
