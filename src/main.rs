//! The `corplex` binary: parse the command line, run, map errors to exit
//! status (2 bad input or usage, 1 anything else).

fn main() {
    use clap::Parser;
    tune_allocator();
    #[cfg(feature = "planning")]
    if std::env::var_os("CORPLEX_KEEP_DENORMALS").is_none() {
        corplex::lm::flush_denormals();
    }
    let cli = corplex::cli::Cli::parse();
    quiet_on_closed_pipe(&cli.command);
    serial_candle_elementwise(&cli.command);
    if let Err(e) = corplex::cli::run(cli) {
        eprintln!("corplex: error: {e}");
        std::process::exit(e.exit_code());
    }
}

/// Keep freed memory in the heap instead of returning every large block to
/// the kernel: candle allocates a fresh buffer per tensor op, and with
/// glibc's defaults each one is a new `mmap` whose pages fault in again
/// (a third of training time went to page faults before this). glibc caps
/// `M_MMAP_THRESHOLD` at 32 MB (a larger value is refused), and a training
/// step's logits are bigger than that, so `mmap` is turned off instead
/// (`M_MMAP_MAX = 0`: every block comes from the heap, which keeps what is
/// freed up to `M_TRIM_THRESHOLD`). `CORPLEX_MALLOC_DEFAULTS=1` keeps
/// glibc's defaults.
fn tune_allocator() {
    if std::env::var_os("CORPLEX_MALLOC_DEFAULTS").is_some() {
        return;
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator settings; called once, first
    // thing in main, before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}

/// `corplex … | head` should end quietly when `head` closes the pipe, as
/// other Unix tools do, instead of panicking in `println!`: commands that
/// only write files and standard output get the default SIGPIPE action
/// back. The network commands keep Rust's default (SIGPIPE ignored), so a
/// client or server closing its socket is an error they handle, never a
/// kill.
fn quiet_on_closed_pipe(command: &corplex::cli::Command) {
    let network = command.uses_network();
    #[cfg(unix)]
    if !network {
        // SAFETY: restores a signal's default action before any other
        // thread exists.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    #[cfg(not(unix))]
    let _ = network;
}

/// The accurate syntax pipeline's inference runs faster with candle's
/// element-wise kernels on the calling thread (`CANDLE_NUM_THREADS=1`;
/// matrix products stay parallel on rayon's pool): candle's pool for those
/// kernels takes one call at a time, so the analysis threads queued on it
/// and its spinning workers took cores from them. Measured on 2 cores: the
/// first 200 LIMA records in 29.6 s instead of 34.8 s, EWT test sentences
/// 8% faster. A value the user set is kept.
fn serial_candle_elementwise(command: &corplex::cli::Command) {
    if command.runs_accurate() && std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        // Before any other thread exists (set_var is not thread-safe).
        std::env::set_var("CANDLE_NUM_THREADS", "1");
    }
}
