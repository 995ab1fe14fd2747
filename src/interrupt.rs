//! Ending a run politely: an [`Interrupt`] flag that [`crate::run_scene`] checks after every substep (the
//! frame in progress is dropped, every finished frame stays), and, on Unix, a [`SignalGuard`] whose
//! SIGINT and SIGTERM handlers (either or both) raise it.
//!
//! The handlers chain to whatever was installed before the first guard (Python's own, for the Python
//! package), so the program's signal handling goes on as before; a second signal, where that previous
//! action was the default one, ends the process the default way at once (a run stuck in a long write can
//! still be stopped). The last guard to go puts the previous actions back. Guards may live on several
//! threads at once (two Python threads advancing two simulations): a signal raises every live guard's flag.

use std::sync::Arc;
use std::sync::atomic::{AtomicI32, AtomicUsize, Ordering};

/// SIGINT's number (Ctrl-C), the same on every Unix.
pub const SIGINT: i32 = 2;
/// SIGTERM's number (`kill`), the same on every Unix.
pub const SIGTERM: i32 = 15;

/// A request to stop at the next substep, shared between the code that runs and whoever stops it (a
/// signal handler through a [`SignalGuard`], another thread). Cloning shares the flag.
#[derive(Debug, Clone, Default)]
pub struct Interrupt {
    /// The signal number that raised it (or any positive value), 0 while none has.
    signal: Arc<AtomicI32>,
    /// 1 + the signal slot of the guard installed for it, 0 while there is none.
    slot: Arc<AtomicUsize>,
}

impl Interrupt {
    /// A flag that is not raised.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks the run to stop; `signal` (positive, e.g. [`SIGINT`]) tells why. The first request is kept.
    pub fn raise(&self, signal: i32) {
        let _ = self.signal.compare_exchange(0, signal.max(1), Ordering::SeqCst, Ordering::SeqCst);
    }

    /// The signal that asked to stop, if one did.
    pub fn pending(&self) -> Option<i32> {
        let own = self.signal.load(Ordering::SeqCst);
        let signal = match (own, self.slot.load(Ordering::SeqCst)) {
            (0, slot) if slot > 0 => slots::signal(slot - 1),
            _ => own,
        };
        (signal != 0).then_some(signal)
    }

    /// Lowers the flag (a request that was looked at and declined).
    pub fn clear(&self) {
        self.signal.store(0, Ordering::SeqCst);
        if let Some(slot) = self.slot.load(Ordering::SeqCst).checked_sub(1) {
            slots::clear(slot);
        }
    }

    /// Exit status of a process that stopped for this request: 128 + the signal (130 for SIGINT, 143 for
    /// SIGTERM), as a shell reports a process that a signal ended.
    pub fn exit_status(signal: i32) -> u8 {
        u8::try_from(128 + signal).unwrap_or(1)
    }
}

/// The flags that signal handlers raise: static, because a handler reaches nothing else, and flags rather
/// than pointers to [`Interrupt`]s, so that a guard going away on one thread can never leave a handler on
/// another with a dangling pointer.
mod slots {
    use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

    /// Guards alive at once, at most.
    pub const COUNT: usize = 64;

    static CLAIMED: [AtomicBool; COUNT] = [const { AtomicBool::new(false) }; COUNT];
    static SIGNAL: [AtomicI32; COUNT] = [const { AtomicI32::new(0) }; COUNT];

    /// A free slot, lowered; `None` when all are taken.
    pub fn claim() -> Option<usize> {
        let slot = (0..COUNT).find(|&slot| CLAIMED[slot].compare_exchange(false, true, Ordering::SeqCst, Ordering::SeqCst).is_ok())?;
        SIGNAL[slot].store(0, Ordering::SeqCst);
        Some(slot)
    }

    pub fn release(slot: usize) {
        CLAIMED[slot].store(false, Ordering::SeqCst);
    }

    pub fn signal(slot: usize) -> i32 {
        SIGNAL[slot].load(Ordering::SeqCst)
    }

    pub fn clear(slot: usize) {
        SIGNAL[slot].store(0, Ordering::SeqCst);
    }

    /// Raises every claimed slot that is not raised yet; whether one of them was raised already (a
    /// repeated signal). Async-signal-safe: atomics only.
    pub fn raise_all(signal: i32) -> bool {
        let mut repeated = false;
        for slot in 0..COUNT {
            if CLAIMED[slot].load(Ordering::SeqCst) {
                repeated |= SIGNAL[slot].compare_exchange(0, signal, Ordering::SeqCst, Ordering::SeqCst).is_err();
            }
        }
        repeated
    }
}

#[cfg(unix)]
pub use unix::SignalGuard;

/// Where signals cannot be caught this way the guard does nothing: a run ends the way the platform ends it.
#[cfg(not(unix))]
#[derive(Debug)]
pub struct SignalGuard;

#[cfg(not(unix))]
impl SignalGuard {
    /// Installs nothing.
    pub fn install(_interrupt: &Interrupt, _signals: &[i32]) -> std::io::Result<Self> {
        Ok(SignalGuard)
    }
}

#[cfg(unix)]
mod unix {
    use std::io;
    use std::ptr;
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicI32, AtomicUsize, Ordering};

    use super::{Interrupt, SIGINT, SIGTERM, slots};

    /// The handled signals; an index into this is a signal's place in the tables below.
    const SIGNALS: [i32; 2] = [SIGINT, SIGTERM];

    // What each signal's action was before the first guard, for the handler to chain to: raw fields that
    // an async-signal-safe handler can load.
    static PREVIOUS_HANDLER: [AtomicUsize; 2] = [AtomicUsize::new(0), AtomicUsize::new(0)];
    static PREVIOUS_FLAGS: [AtomicI32; 2] = [AtomicI32::new(0), AtomicI32::new(0)];

    /// Per signal: guards that handle it, and the action the first of them replaced. Only guards take it,
    /// never the handler.
    static INSTALLED: Mutex<[(usize, Option<libc::sigaction>); 2]> = Mutex::new([(0, None), (0, None)]);

    /// SIGINT and/or SIGTERM raise an [`Interrupt`] while this lives (see the module docs).
    #[derive(Debug)]
    pub struct SignalGuard {
        interrupt: Interrupt,
        slot: usize,
        /// The interrupt's slot before this guard (guards for one interrupt nest).
        outer_slot: usize,
        /// Which of `SIGNALS` this guard handles.
        handles: [bool; 2],
    }

    impl SignalGuard {
        /// Installs the handlers of `signals` (of [`SIGINT`] and [`SIGTERM`]; others are an `InvalidInput`
        /// error); `interrupt` is raised with the signal's number when one arrives. A signal that is
        /// ignored (`nohup`, a shell's background job) stays ignored.
        pub fn install(interrupt: &Interrupt, signals: &[i32]) -> io::Result<Self> {
            if let Some(other) = signals.iter().find(|s| !SIGNALS.contains(s)) {
                return Err(io::Error::new(io::ErrorKind::InvalidInput, format!("signal {other} is not SIGINT or SIGTERM")));
            }
            let slot = slots::claim().ok_or_else(|| io::Error::other(format!("more than {} signal guards at once", slots::COUNT)))?;
            let outer_slot = interrupt.slot.swap(slot + 1, Ordering::SeqCst);
            // From here on a failure drops the guard, which undoes what was done.
            let mut guard = Self { interrupt: interrupt.clone(), slot, outer_slot, handles: [false; 2] };
            let mut installed = super::lock(&INSTALLED);
            for (index, &signal) in SIGNALS.iter().enumerate().filter(|(_, s)| signals.contains(s)) {
                let (count, previous) = &mut installed[index];
                if *count == 0 {
                    // SAFETY: reads the current action into an owned struct.
                    let mut current: libc::sigaction = unsafe { std::mem::zeroed() };
                    if unsafe { libc::sigaction(signal, ptr::null(), &mut current) } != 0 {
                        return Err(io::Error::last_os_error());
                    }
                    if current.sa_sigaction == libc::SIG_IGN {
                        continue;
                    }
                    PREVIOUS_HANDLER[index].store(current.sa_sigaction, Ordering::SeqCst);
                    PREVIOUS_FLAGS[index].store(current.sa_flags, Ordering::SeqCst);
                    // SAFETY: installs an owned, initialised action whose handler is async-signal-safe.
                    unsafe {
                        let mut action: libc::sigaction = std::mem::zeroed();
                        action.sa_sigaction = on_signal as *const () as usize;
                        action.sa_flags = libc::SA_SIGINFO | libc::SA_RESTART;
                        libc::sigemptyset(&mut action.sa_mask);
                        if libc::sigaction(signal, &action, ptr::null_mut()) != 0 {
                            return Err(io::Error::last_os_error());
                        }
                    }
                    *previous = Some(current);
                }
                *count += 1;
                guard.handles[index] = true;
            }
            drop(installed);
            Ok(guard)
        }
    }

    impl Drop for SignalGuard {
        fn drop(&mut self) {
            let mut installed = super::lock(&INSTALLED);
            for (index, &signal) in SIGNALS.iter().enumerate().filter(|&(index, _)| self.handles[index]) {
                let (count, previous) = &mut installed[index];
                *count -= 1;
                if *count == 0
                    && let Some(previous) = previous.take()
                {
                    // SAFETY: puts back the action the first guard replaced.
                    unsafe {
                        libc::sigaction(signal, &previous, ptr::null_mut());
                    }
                }
            }
            drop(installed);
            // A signal that came stays visible on the interrupt after the guard.
            let signal = slots::signal(self.slot);
            if signal != 0 {
                self.interrupt.raise(signal);
            }
            self.interrupt.slot.store(self.outer_slot, Ordering::SeqCst);
            slots::release(self.slot);
        }
    }

    /// Raises every live guard's flag, then hands the signal to the action that was there before the
    /// first guard. Async-signal-safe: atomics, and `sigaction`/`raise` for a repeated signal.
    extern "C" fn on_signal(signal: libc::c_int, info: *mut libc::siginfo_t, context: *mut libc::c_void) {
        let Some(index) = SIGNALS.iter().position(|&s| s == signal) else { return };
        let repeated = slots::raise_all(signal);
        let handler = PREVIOUS_HANDLER[index].load(Ordering::SeqCst);
        let flags = PREVIOUS_FLAGS[index].load(Ordering::SeqCst);
        if handler == libc::SIG_DFL {
            if repeated {
                // SAFETY: async-signal-safe calls; the default action then ends the process.
                unsafe {
                    let mut action: libc::sigaction = std::mem::zeroed();
                    action.sa_sigaction = libc::SIG_DFL;
                    libc::sigaction(signal, &action, ptr::null_mut());
                    libc::raise(signal);
                }
            }
        } else if handler != libc::SIG_IGN {
            // SAFETY: `handler` is the function the previous action installed, with the signature its
            // flags declare.
            unsafe {
                if flags & libc::SA_SIGINFO != 0 {
                    let chained = std::mem::transmute::<usize, extern "C" fn(libc::c_int, *mut libc::siginfo_t, *mut libc::c_void)>(handler);
                    chained(signal, info, context);
                } else {
                    let chained = std::mem::transmute::<usize, extern "C" fn(libc::c_int)>(handler);
                    chained(signal);
                }
            }
        }
    }
}

#[cfg(unix)]
fn lock<T>(mutex: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_request_is_kept_and_clear_lowers_it() {
        let interrupt = Interrupt::new();
        assert_eq!(interrupt.pending(), None);
        let shared = interrupt.clone();
        shared.raise(SIGTERM);
        interrupt.raise(SIGINT);
        assert_eq!(interrupt.pending(), Some(SIGTERM));
        interrupt.clear();
        assert_eq!(shared.pending(), None);
        assert_eq!((Interrupt::exit_status(SIGINT), Interrupt::exit_status(SIGTERM)), (130, 143));
    }

    #[cfg(unix)]
    #[test]
    fn guards_take_and_give_back_their_slots() {
        let (first, second) = (Interrupt::new(), Interrupt::new());
        let outer = SignalGuard::install(&first, &[]).expect("a guard for no signal");
        let inner = SignalGuard::install(&second, &[]).expect("a second guard");
        assert!(SignalGuard::install(&first, &[9]).is_err(), "only SIGINT and SIGTERM are handled");
        slots::raise_all(SIGTERM);
        assert_eq!((first.pending(), second.pending()), (Some(SIGTERM), Some(SIGTERM)));
        drop(outer);
        drop(inner);
        assert_eq!(first.pending(), Some(SIGTERM), "the signal stays on the interrupt after its guard");
        first.clear();
        assert_eq!(first.pending(), None);
    }
}
