//! Interrupts: Ctrl-C, SIGTERM and SIGHUP, as flags the runtime and the
//! scripts poll (`interrupted()`), so a run can save before it stops. A
//! signal thread reads a self-pipe the handler writes to; a supervisor
//! (`drive sweep`) only counts the signals, to forward them.

use std::sync::atomic::{AtomicBool, AtomicI32, AtomicUsize, Ordering};

/// A Ctrl-C / SIGTERM arrived (what `interrupted()` reports).
static INTERRUPTED: AtomicBool = AtomicBool::new(false);
/// The running script must stop at its next operation.
static STOP: AtomicBool = AtomicBool::new(false);
/// The script checks `interrupted()` itself (see `handle_interrupts`).
static SCRIPT_HANDLES: AtomicBool = AtomicBool::new(false);
/// This process supervises others (`drive sweep`): signals are only counted,
/// for it to forward; they never stop or exit it.
static SUPERVISING: AtomicBool = AtomicBool::new(false);
static SIGNALS: AtomicUsize = AtomicUsize::new(0);
/// The first and the latest interrupting signal's number (0: none yet).
static FIRST_SIGNAL: AtomicI32 = AtomicI32::new(0);
static LAST_SIGNAL: AtomicI32 = AtomicI32::new(0);
static HANDLER: std::sync::Once = std::sync::Once::new();
/// The write end of the self-pipe the signal handler writes to.
static SIGNAL_PIPE: AtomicI32 = AtomicI32::new(-1);

/// The signals handled as an interrupt: Ctrl-C, a batch scheduler's stop,
/// a closed terminal.
const INTERRUPT_SIGNALS: [i32; 3] = [libc::SIGINT, libc::SIGTERM, libc::SIGHUP];

/// Whether Ctrl-C or SIGTERM has been received since the last reset.
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// Whether the running script has been told to stop.
pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// Says whether the script handles interrupts itself. Then the first
/// Ctrl-C only sets [`interrupted`]; the second stops the script.
pub fn set_handles_interrupts(on: bool) {
    SCRIPT_HANDLES.store(on, Ordering::SeqCst);
}

/// Makes this process a supervisor of child processes: interrupts are only
/// counted ([`signal_count`], [`last_signal`]) for it to forward.
pub fn set_supervising(on: bool) {
    SUPERVISING.store(on, Ordering::SeqCst);
}

/// Interrupting signals received since the last reset.
pub fn signal_count() -> usize {
    SIGNALS.load(Ordering::SeqCst)
}

/// The number of the latest interrupting signal (0: none).
pub fn last_signal() -> i32 {
    LAST_SIGNAL.load(Ordering::SeqCst)
}

/// The exit status of a process stopped by an interrupt: 128 + the first
/// signal's number, as a shell reports it (130 for SIGINT, 143 for
/// SIGTERM); 130 when there was none.
pub fn interrupt_exit_code() -> i32 {
    match FIRST_SIGNAL.load(Ordering::SeqCst) {
        0 => 128 + libc::SIGINT,
        signal => 128 + signal,
    }
}

/// The signal's usual name (`SIGTERM`).
pub fn signal_name(signal: i32) -> String {
    match signal {
        libc::SIGINT => "SIGINT".into(),
        libc::SIGTERM => "SIGTERM".into(),
        libc::SIGHUP => "SIGHUP".into(),
        libc::SIGKILL => "SIGKILL".into(),
        libc::SIGUSR1 => "SIGUSR1".into(),
        other => format!("signal {other}"),
    }
}

/// What a Ctrl-C does; also callable directly (tests, the REPL).
pub fn request_interrupt() {
    request_interrupt_by(libc::SIGINT);
}

/// What interrupting signal `signal` does (see [`request_interrupt`]).
pub fn request_interrupt_by(signal: i32) {
    let count = SIGNALS.fetch_add(1, Ordering::SeqCst) + 1;
    let _ = FIRST_SIGNAL.compare_exchange(0, signal, Ordering::SeqCst, Ordering::SeqCst);
    LAST_SIGNAL.store(signal, Ordering::SeqCst);
    INTERRUPTED.store(true, Ordering::SeqCst);
    if SUPERVISING.load(Ordering::SeqCst) {
        return;
    }
    let handles = SCRIPT_HANDLES.load(Ordering::SeqCst);
    if !handles || count >= 2 {
        STOP.store(true, Ordering::SeqCst);
    }
    // A stop that is not obeyed means native code is busy: a further signal exits.
    let force_at = if handles { 3 } else { 2 };
    if count >= force_at {
        eprintln!("drive: interrupted again, exiting now");
        std::process::exit(interrupt_exit_code());
    }
}

/// Clears the interrupt state (the REPL does so after each input).
pub fn reset_interrupt() {
    SIGNALS.store(0, Ordering::SeqCst);
    FIRST_SIGNAL.store(0, Ordering::SeqCst);
    LAST_SIGNAL.store(0, Ordering::SeqCst);
    INTERRUPTED.store(false, Ordering::SeqCst);
    STOP.store(false, Ordering::SeqCst);
}

/// The signal handler proper: one write(2) of the signal's number to the
/// self-pipe (async-signal-safe), errno preserved.
extern "C" fn on_signal(signal: libc::c_int) {
    let errno = std::io::Error::last_os_error().raw_os_error();
    let fd = SIGNAL_PIPE.load(Ordering::Relaxed);
    if fd >= 0 {
        let byte = signal as u8;
        // SAFETY: writes one byte from a live local to a pipe we own.
        unsafe { libc::write(fd, (&byte as *const u8).cast(), 1) };
    }
    if let Some(errno) = errno {
        set_errno(errno);
    }
}

#[cfg(target_os = "linux")]
fn set_errno(value: i32) {
    // SAFETY: the thread's errno slot.
    unsafe { *libc::__errno_location() = value };
}

#[cfg(not(target_os = "linux"))]
fn set_errno(value: i32) {
    // SAFETY: the thread's errno slot.
    unsafe { *libc::__error() = value };
}

/// What the signal thread does with each signal read from the self-pipe.
fn on_interrupt_signal(signal: i32) {
    if SIGNALS.load(Ordering::SeqCst) == 0 && !SUPERVISING.load(Ordering::SeqCst) {
        let name = signal_name(signal);
        if SCRIPT_HANDLES.load(Ordering::SeqCst) {
            eprintln!(
                "drive: {name} received; the script will stop when it can (again to stop now)"
            );
        } else {
            eprintln!("drive: {name} received; stopping (again to force)");
        }
    }
    request_interrupt_by(signal);
}

/// The self-pipe, its reader thread and the handlers of [`INTERRUPT_SIGNALS`]:
/// the handler itself only writes the signal's number; the thread acts on it.
fn install_signal_thread() -> std::io::Result<()> {
    let mut fds = [0; 2];
    // SAFETY: pipe2 fills the two descriptors.
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    let (read_fd, write_fd) = (fds[0], fds[1]);
    SIGNAL_PIPE.store(write_fd, Ordering::SeqCst);
    std::thread::Builder::new()
        .name("drive-signals".into())
        .spawn(move || loop {
            let mut byte = 0u8;
            // SAFETY: reads one byte into a live local from the pipe we own.
            let n = unsafe { libc::read(read_fd, (&mut byte as *mut u8).cast(), 1) };
            if n == 1 {
                on_interrupt_signal(i32::from(byte));
            } else if n < 0
                && std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted
            {
                continue;
            } else {
                break;
            }
        })?;
    for signal in INTERRUPT_SIGNALS {
        // SAFETY: a zeroed sigaction is valid; we set the handler, flags and an empty mask.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            action.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut action.sa_mask);
            if libc::sigaction(signal, &action, std::ptr::null_mut()) != 0 {
                return Err(std::io::Error::last_os_error());
            }
        }
    }
    Ok(())
}

/// Installs the Ctrl-C / SIGTERM / SIGHUP handler once per process.
pub fn install_interrupt_handler() {
    HANDLER.call_once(|| {
        if let Err(e) = install_signal_thread() {
            tracing::warn!("cannot install the Ctrl-C handler: {e}");
        }
    });
}
