//! The background threads of the devices and peers: [`StoppableThread`], a named thread with a
//! stop flag that dropping it sets and joins, and [`lock`], a mutex lock that survives a
//! panicked holder.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;

/// Locks `m`, taking the data even if a thread panicked while holding it: the data the devices
/// share (a frame slot, register banks, a driver) is consistent between statements, and a
/// panic is reported where it happened, not again at every later lock.
pub fn lock<T: ?Sized>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// A named background thread that runs until its stop flag is set. [`StoppableThread::stop`]
/// or drop sets the flag, runs the wake-up given to [`StoppableThread::on_stop`] (for a thread
/// that blocks on something other than the flag) and joins the thread.
pub struct StoppableThread {
    stop: Arc<AtomicBool>,
    // Behind a mutex only so that the handle is `Sync`; it is taken through `&mut self`.
    wake: Mutex<Option<Box<dyn FnOnce() + Send>>>,
    thread: Option<JoinHandle<()>>,
}

impl StoppableThread {
    /// Starts `body` on a thread called `name`; `body` returns once the flag it is given reads
    /// true (load it with `Ordering::Relaxed`).
    pub fn spawn<F>(name: impl Into<String>, body: F) -> std::io::Result<Self>
    where
        F: FnOnce(&AtomicBool) + Send + 'static,
    {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || body(&flag))?;
        Ok(Self {
            stop,
            wake: Mutex::new(None),
            thread: Some(thread),
        })
    }

    /// Runs `wake` when the thread is stopped, after the flag is set and before the join.
    pub fn on_stop(mut self, wake: impl FnOnce() + Send + 'static) -> Self {
        self.wake = Mutex::new(Some(Box::new(wake)));
        self
    }

    /// Whether the thread is still running (it has not returned or panicked).
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Sets the stop flag, wakes the thread and joins it; later calls do nothing. A panic of
    /// the thread is not propagated (it was reported when it happened).
    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        let wake = self
            .wake
            .get_mut()
            .unwrap_or_else(|e| e.into_inner())
            .take();
        if let Some(wake) = wake {
            wake();
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for StoppableThread {
    fn drop(&mut self) {
        self.stop();
    }
}

impl std::fmt::Debug for StoppableThread {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StoppableThread")
            .field("running", &self.is_running())
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;
    use std::time::Duration;

    #[test]
    fn drop_sets_the_flag_wakes_and_joins() {
        let (tx, rx) = mpsc::channel::<()>();
        let ran_to_end = Arc::new(AtomicBool::new(false));
        let end = Arc::clone(&ran_to_end);
        let t = StoppableThread::spawn("test-stoppable", move |stop| {
            // Blocks on the channel, not on the flag: only the wake-up ends the wait.
            let _ = rx.recv();
            assert!(
                stop.load(Ordering::Relaxed),
                "woken only after the flag is set"
            );
            end.store(true, Ordering::Relaxed);
        })
        .unwrap()
        .on_stop(move || drop(tx));
        std::thread::sleep(Duration::from_millis(10));
        assert!(t.is_running());
        drop(t);
        assert!(
            ran_to_end.load(Ordering::Relaxed),
            "joined: the body finished"
        );
    }

    #[test]
    fn stop_is_idempotent_and_survives_a_panicked_thread() {
        let mut t = StoppableThread::spawn("test-panics", |_| panic!("on purpose")).unwrap();
        t.stop();
        assert!(!t.is_running());
        t.stop();
    }

    #[test]
    fn lock_takes_the_data_of_a_poisoned_mutex() {
        let m = Arc::new(Mutex::new(7));
        let m2 = Arc::clone(&m);
        let _ = std::thread::spawn(move || {
            let _g = m2.lock().unwrap();
            panic!("poisons the mutex");
        })
        .join();
        assert!(m.is_poisoned());
        assert_eq!(*lock(&m), 7);
    }
}
