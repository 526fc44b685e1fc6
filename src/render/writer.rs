//! Frame files encoded and written on worker threads while the next frames
//! render: PNG and EXR encoding costs about as much CPU time as a software
//! rasteriser's single-threaded stages leave idle, so on the render's
//! thread it would add to every frame. Each job writes one whole file
//! (atomically), so the bytes do not depend on which worker runs it or when.

use crate::{Error, Result};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// One file's encoding and writing.
type Job = Box<dyn FnOnce() -> Result<()> + Send>;

/// Workers behind a bounded queue; the first error any job returns is the
/// pool's, reported by the next [`Writers::submit`] or by [`Writers::finish`].
pub struct Writers {
    queue: Option<SyncSender<Job>>,
    workers: Vec<JoinHandle<()>>,
    failed: Arc<Mutex<Option<Error>>>,
}

/// Jobs waiting per worker: each holds a frame (8.3 MB of RGBA at 1080p).
const QUEUE_PER_WORKER: usize = 3;

impl Writers {
    /// `threads` workers (at least one).
    pub fn new(threads: usize) -> Result<Writers> {
        let threads = threads.max(1);
        let (queue, jobs) = sync_channel::<Job>(QUEUE_PER_WORKER * threads);
        let jobs = Arc::new(Mutex::new(jobs));
        let failed = Arc::new(Mutex::new(None));
        let mut workers = Vec::with_capacity(threads);
        for i in 0..threads {
            let (jobs, failed) = (Arc::clone(&jobs), Arc::clone(&failed));
            let w = std::thread::Builder::new()
                .name(format!("frame-writer-{i}"))
                .spawn(move || work(&jobs, &failed))
                .map_err(|e| Error::Invalid(format!("could not start a frame writer thread: {e}")))?;
            workers.push(w);
        }
        Ok(Writers {
            queue: Some(queue),
            workers,
            failed,
        })
    }

    /// The workers a render on this machine gets: every core but the one
    /// that drives the device, and at least one.
    pub fn for_this_machine() -> Result<Writers> {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Writers::new(cores.saturating_sub(1))
    }

    /// Queues a job; waits while the queue is full. An earlier job's error
    /// is returned here instead (nothing more is queued after one).
    pub fn submit(&self, job: impl FnOnce() -> Result<()> + Send + 'static) -> Result<()> {
        self.check()?;
        let sent = self.queue.as_ref().is_some_and(|q| q.send(Box::new(job)).is_ok());
        if sent {
            Ok(())
        } else {
            self.check()?;
            Err(Error::Invalid("the frame writers stopped".into()))
        }
    }

    /// The first error so far, as its message (the error itself stays for
    /// [`Writers::finish`]).
    fn check(&self) -> Result<()> {
        match self.failed.lock() {
            Ok(f) => f.as_ref().map_or(Ok(()), |e| Err(Error::Invalid(e.to_string()))),
            Err(_) => Err(Error::Invalid("a frame writer panicked".into())),
        }
    }

    /// Waits for every queued job; the first error of any.
    pub fn finish(mut self) -> Result<()> {
        self.join()?;
        match self.failed.lock().map(|mut f| f.take()) {
            Ok(Some(e)) => Err(e),
            Ok(None) => Ok(()),
            Err(_) => Err(Error::Invalid("a frame writer panicked".into())),
        }
    }

    fn join(&mut self) -> Result<()> {
        drop(self.queue.take());
        let mut panicked = false;
        for w in self.workers.drain(..) {
            panicked |= w.join().is_err();
        }
        match panicked {
            true => Err(Error::Invalid("a frame writer panicked".into())),
            false => Ok(()),
        }
    }
}

impl Drop for Writers {
    /// Abandoned (an error elsewhere): the jobs queued still finish, each
    /// file whole or not at all.
    fn drop(&mut self) {
        let _ = self.join();
    }
}

/// A worker: jobs until the queue closes; after an error it drains the
/// queue without running the rest.
fn work(jobs: &Mutex<Receiver<Job>>, failed: &Mutex<Option<Error>>) {
    loop {
        let job = match jobs.lock() {
            Ok(rx) => rx.recv(),
            Err(_) => return,
        };
        let Ok(job) = job else { return };
        if failed.lock().is_ok_and(|f| f.is_some()) {
            continue;
        }
        if let Err(e) = job() {
            if let Ok(mut f) = failed.lock() {
                f.get_or_insert(e);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn every_job_runs_and_the_first_error_is_reported() {
        let done = Arc::new(AtomicUsize::new(0));
        let w = Writers::new(3).unwrap();
        for _ in 0..50 {
            let d = Arc::clone(&done);
            w.submit(move || {
                d.fetch_add(1, Ordering::SeqCst);
                Ok(())
            })
            .unwrap();
        }
        w.finish().unwrap();
        assert_eq!(done.load(Ordering::SeqCst), 50);

        let w = Writers::new(2).unwrap();
        w.submit(|| Err(Error::Invalid("disk full writing a.png".into())))
            .unwrap();
        let ran = Arc::new(AtomicUsize::new(0));
        // Jobs after the failure are refused or skipped, never run.
        std::thread::sleep(std::time::Duration::from_millis(50));
        for _ in 0..20 {
            let r = Arc::clone(&ran);
            if let Err(e) = w.submit(move || {
                r.fetch_add(1, Ordering::SeqCst);
                Ok(())
            }) {
                assert!(e.to_string().contains("disk full writing a.png"), "{e}");
            }
        }
        let e = w.finish().unwrap_err();
        assert!(e.to_string().contains("disk full writing a.png"), "{e}");
        assert_eq!(ran.load(Ordering::SeqCst), 0);
    }
}
