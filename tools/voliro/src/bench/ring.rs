//! The baselines: a ring of processes (the voliro binary re-executed as `voliro bench-stage`),
//! each sleeping until its input comes and then passing the message on, like the lockstep
//! chain. Stage 0 times each cycle (send to stage 1 … until stage n−1's message is back).
//!
//! Transports: a raw futex on shared memory (the floor: a wake and a wait per hop), Unix
//! datagram sockets (blocking `recv`), iceoryx2 through the stack's own ports and wait strategy
//! (`Bus::publisher`/`waking_subscriber`, whatever `VOLIRO_WAKEUP` selects), and raw iceoryx2
//! slices of any size with the stack's doorbell (the message-size sweep).

use std::io::Write;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};
use voliro_interfaces::{Header, Topic, ZeroCopySend, QOS_STREAM};
use voliro_runtime::doorbell::Doorbell;
use voliro_runtime::prelude::*;

/// The size of the baselines' messages: the issue's, between an IMU sample and a setpoint.
pub const RING_MESSAGE_BYTES: usize = 136;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// A futex word and the message in one shared-memory slot per stage.
    Futex,
    /// One Unix datagram socket per stage.
    Uds,
    /// The stack's ports (iceoryx2 data, the stack's wake-up).
    Stack,
    /// iceoryx2 `[u8]` slices of `--size` bytes, woken by the stack's doorbell.
    Slice,
}

/// `voliro bench-stage`: one process of a ring (hidden; `voliro bench` starts these).
#[derive(Debug, Clone, clap::Args)]
pub struct StageArgs {
    #[arg(long, value_enum)]
    pub transport: Transport,
    /// The ring's name: its files and services.
    #[arg(long)]
    pub ring: String,
    #[arg(long)]
    pub index: usize,
    #[arg(long, default_value_t = 5)]
    pub stages: usize,
    /// Message size, bytes (`slice` only; the others send 136).
    #[arg(long, default_value_t = RING_MESSAGE_BYTES)]
    pub size: usize,
    /// Stage 0: cycles to time, after `--warmup` untimed ones.
    #[arg(long, default_value_t = 10_000)]
    pub cycles: usize,
    #[arg(long, default_value_t = 1_000)]
    pub warmup: usize,
    /// Stage 0: start a cycle at this rate (0: each as soon as the last is back).
    #[arg(long, default_value_t = 0.0)]
    pub rate_hz: f64,
    /// The stack's config directory (`stack` transport: iceoryx2.toml).
    #[arg(long)]
    pub config_dir: Option<PathBuf>,
}

/// What one stage reports on its stdout when the ring stops.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageReport {
    pub index: usize,
    /// User + system CPU time from the first timed cycle to the stop, s.
    pub cpu_s: f64,
    /// Wall time over the same span, s.
    pub wall_s: f64,
    pub max_rss_kb: u64,
    /// Stage 0: each timed cycle, µs.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub cycles_us: Vec<f64>,
}

/// One hop's endpoints: receive from the previous stage, send to the next.
trait Hop {
    fn send(&mut self, message: &[u8]) -> anyhow::Result<()>;
    /// Waits for a message for at most `timeout`; true with it in `into`.
    fn receive(&mut self, into: &mut [u8], timeout: Duration) -> anyhow::Result<bool>;
}

/// The first byte of a message: what it is.
const KIND_CYCLE: u8 = 1;
const KIND_STOP: u8 = 2;
const KIND_PROBE: u8 = 3;

pub fn run_stage(args: &StageArgs) -> anyhow::Result<()> {
    if args.stages < 2 || args.index >= args.stages {
        bail!("stage {} of {}: not a ring", args.index, args.stages);
    }
    // What is passed on (kind, cycle, the rest of 136 bytes); a slice message is larger.
    let size = RING_MESSAGE_BYTES;
    let mut hop: Box<dyn Hop> = match args.transport {
        Transport::Futex => Box::new(FutexHop::open(args)?),
        Transport::Uds => Box::new(UdsHop::open(args)?),
        Transport::Stack => Box::new(StackHop::open(args)?),
        Transport::Slice => Box::new(SliceHop::open(args, args.size.max(16))?),
    };
    let mut message = vec![0u8; size];
    let report = if args.index == 0 {
        lead(args, hop.as_mut(), &mut message)?
    } else {
        follow(args, hop.as_mut(), &mut message)?
    };
    let mut out = std::io::stdout().lock();
    writeln!(out, "{}", serde_json::to_string(&report)?)?;
    Ok(())
}

/// Stage 0: closes the ring with probes, then times the cycles, then stops the others.
fn lead(args: &StageArgs, hop: &mut dyn Hop, message: &mut [u8]) -> anyhow::Result<StageReport> {
    // Every stage is up once a probe comes back round.
    let start = Instant::now();
    loop {
        message[0] = KIND_PROBE;
        hop.send(message)?;
        if hop.receive(message, Duration::from_millis(20))? && message[0] == KIND_PROBE {
            break;
        }
        if start.elapsed() > Duration::from_secs(30) {
            bail!("the ring did not close within 30 s");
        }
    }
    // Let stray probes die out: stage 0 forwards nothing meanwhile.
    let quiet = Instant::now();
    while quiet.elapsed() < Duration::from_millis(50) {
        hop.receive(message, Duration::from_millis(10))?;
    }
    let period = (args.rate_hz > 0.0).then(|| Duration::from_secs_f64(1.0 / args.rate_hz));
    let mut cycles_us = Vec::with_capacity(args.cycles);
    let mut usage = None;
    let mut next = Instant::now();
    for cycle in 0..args.warmup + args.cycles {
        if cycle == args.warmup {
            usage = Some(Usage::now());
        }
        if let Some(period) = period {
            let now = Instant::now();
            if now < next {
                std::thread::sleep(next - now);
            }
            next += period;
        }
        let sent = Instant::now();
        message[0] = KIND_CYCLE;
        message[8..16].copy_from_slice(&(cycle as u64).to_le_bytes());
        hop.send(message)?;
        loop {
            if !hop.receive(message, Duration::from_secs(5))? {
                bail!("cycle {cycle}: no message back within 5 s");
            }
            if message[0] == KIND_CYCLE
                && u64::from_le_bytes(message[8..16].try_into().expect("8 bytes")) == cycle as u64
            {
                break;
            }
        }
        if cycle >= args.warmup {
            cycles_us.push(sent.elapsed().as_secs_f64() * 1e6);
        }
    }
    let report = usage.unwrap_or_else(Usage::now).report(0);
    message[0] = KIND_STOP;
    hop.send(message)?;
    Ok(StageReport {
        cycles_us,
        ..report
    })
}

/// Stages 1…n−1: pass every message on; stop on the stop message.
fn follow(args: &StageArgs, hop: &mut dyn Hop, message: &mut [u8]) -> anyhow::Result<StageReport> {
    let mut usage = None;
    let mut seen = 0usize;
    loop {
        if !hop.receive(message, Duration::from_secs(60))? {
            bail!("stage {}: nothing for 60 s", args.index);
        }
        if message[0] == KIND_CYCLE {
            seen += 1;
            if seen == args.warmup + 1 {
                usage = Some(Usage::now());
            }
        }
        // Pass it on: the last stage to stage 0, which needs the stop to end, too.
        hop.send(message)?;
        if message[0] == KIND_STOP {
            return Ok(usage.unwrap_or_else(Usage::now).report(args.index));
        }
    }
}

/// CPU and wall time at a point, to report the span since.
struct Usage {
    cpu_s: f64,
    at: Instant,
}

impl Usage {
    fn now() -> Self {
        Self {
            cpu_s: rusage().0,
            at: Instant::now(),
        }
    }

    fn report(&self, index: usize) -> StageReport {
        let (cpu_s, max_rss_kb) = rusage();
        StageReport {
            index,
            cpu_s: cpu_s - self.cpu_s,
            wall_s: self.at.elapsed().as_secs_f64(),
            max_rss_kb,
            cycles_us: Vec::new(),
        }
    }
}

fn rusage() -> (f64, u64) {
    // SAFETY: getrusage fills the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    (
        seconds(usage.ru_utime) + seconds(usage.ru_stime),
        usage.ru_maxrss as u64,
    )
}

// ---- the raw futex ring --------------------------------------------------------------------

/// One slot per stage, written by the stage before it: a futex sequence and the message.
#[repr(C, align(64))]
struct Slot {
    seq: AtomicU32,
    message: [u8; 256],
}

fn futex_path(ring: &str) -> PathBuf {
    PathBuf::from(format!("/dev/shm/voliro_ring_{ring}"))
}

struct FutexHop {
    base: *mut Slot,
    stages: usize,
    index: usize,
    seen: u32,
    _file: std::fs::File,
}

impl FutexHop {
    fn open(args: &StageArgs) -> anyhow::Result<Self> {
        let path = futex_path(&args.ring);
        let len = std::mem::size_of::<Slot>() * args.stages;
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        if file.metadata()?.len() < len as u64 {
            file.set_len(len as u64)?;
        }
        // SAFETY: a shared mapping of a file of at least `len` bytes.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            bail!(
                "mmap {}: {}",
                path.display(),
                std::io::Error::last_os_error()
            );
        }
        let mut hop = Self {
            base: ptr as *mut Slot,
            stages: args.stages,
            index: args.index,
            seen: 0,
            _file: file,
        };
        hop.seen = hop.slot(args.index).seq.load(Ordering::Acquire);
        Ok(hop)
    }

    fn slot(&self, i: usize) -> &Slot {
        // SAFETY: i < stages, inside the mapping; the sequence is atomic, the message is
        // written only by the one stage before it, before its sequence is released.
        unsafe { &*self.base.add(i) }
    }
}

impl Hop for FutexHop {
    fn send(&mut self, message: &[u8]) -> anyhow::Result<()> {
        let next = (self.index + 1) % self.stages;
        let slot = self.slot(next);
        // SAFETY: this stage is the only writer of the next slot's message.
        unsafe {
            let dst = slot.message.as_ptr() as *mut u8;
            std::ptr::copy_nonoverlapping(message.as_ptr(), dst, message.len());
        }
        slot.seq.fetch_add(1, Ordering::Release);
        // The floor as the issue defines it: a wake per hop, whether or not anyone sleeps.
        unsafe {
            libc::syscall(libc::SYS_futex, &slot.seq, libc::FUTEX_WAKE, 1);
        }
        Ok(())
    }

    fn receive(&mut self, into: &mut [u8], timeout: Duration) -> anyhow::Result<bool> {
        let deadline = Instant::now() + timeout;
        loop {
            let seq = self.slot(self.index).seq.load(Ordering::Acquire);
            if seq != self.seen {
                self.seen = seq;
                into.copy_from_slice(&self.slot(self.index).message[..into.len()]);
                return Ok(true);
            }
            let slot = self.slot(self.index);
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            let left = deadline - now;
            let spec = libc::timespec {
                tv_sec: left.as_secs() as libc::time_t,
                tv_nsec: left.subsec_nanos() as libc::c_long,
            };
            unsafe {
                libc::syscall(libc::SYS_futex, &slot.seq, libc::FUTEX_WAIT, seq, &spec);
            }
        }
    }
}

// ---- Unix datagram sockets -----------------------------------------------------------------

fn uds_path(ring: &str, index: usize) -> PathBuf {
    std::env::temp_dir().join(format!("voliro_ring_{ring}_{index}.sock"))
}

struct UdsHop {
    socket: std::os::unix::net::UnixDatagram,
    next: PathBuf,
}

impl UdsHop {
    fn open(args: &StageArgs) -> anyhow::Result<Self> {
        let own = uds_path(&args.ring, args.index);
        let _ = std::fs::remove_file(&own);
        let socket = std::os::unix::net::UnixDatagram::bind(&own)
            .with_context(|| format!("cannot bind {}", own.display()))?;
        Ok(Self {
            socket,
            next: uds_path(&args.ring, (args.index + 1) % args.stages),
        })
    }
}

impl Hop for UdsHop {
    fn send(&mut self, message: &[u8]) -> anyhow::Result<()> {
        // Until the next stage has bound its socket, its message is lost: a probe retries.
        let _ = self.socket.send_to(message, &self.next);
        Ok(())
    }

    fn receive(&mut self, into: &mut [u8], timeout: Duration) -> anyhow::Result<bool> {
        self.socket
            .set_read_timeout(Some(timeout.max(Duration::from_micros(1))))?;
        match self.socket.recv(into) {
            Ok(_) => Ok(true),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                Ok(false)
            }
            Err(e) => Err(e.into()),
        }
    }
}

impl Drop for UdsHop {
    fn drop(&mut self) {
        if let Ok(address) = self.socket.local_addr() {
            if let Some(path) = address.as_pathname() {
                let _ = std::fs::remove_file(path);
            }
        }
    }
}

// ---- the stack's ports ---------------------------------------------------------------------

/// A 136-byte message, as the stack's ports carry them.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("voliro::bench::RingMessage::v1")]
pub struct RingMessage {
    pub header: Header,
    pub body: [u8; RING_MESSAGE_BYTES - std::mem::size_of::<Header>()],
}

impl Message for RingMessage {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn is_finite(&self) -> bool {
        true
    }
    fn poison(&mut self) {}
    fn garble(&mut self, _random: &mut dyn FnMut(usize) -> u64) {}
}

fn ring_topic(index: usize) -> Topic<RingMessage> {
    let name: &'static str = Box::leak(format!("bench/ring/{index}").into_boxed_str());
    Topic::new(name, QOS_STREAM, voliro_interfaces::Delivery::Stream)
}

struct StackHop {
    _bus: Bus,
    input: Subscriber<RingMessage>,
    output: Publisher<RingMessage>,
    seq: u64,
}

impl StackHop {
    fn open(args: &StageArgs) -> anyhow::Result<Self> {
        let config_dir = args
            .config_dir
            .clone()
            .context("the stack transport needs --config-dir")?;
        let service = ServiceArgs::new(config_dir, format!("bench-{}", args.ring));
        let bus = Bus::open(&format!("ring-{}", args.index), &service)?;
        let input = bus.waking_subscriber(ring_topic(args.index), 4)?;
        let output = bus.publisher(ring_topic((args.index + 1) % args.stages))?;
        Ok(Self {
            _bus: bus,
            input,
            output,
            seq: 0,
        })
    }
}

impl Hop for StackHop {
    fn send(&mut self, message: &[u8]) -> anyhow::Result<()> {
        let mut out = RingMessage {
            header: Header::default(),
            body: [0; RING_MESSAGE_BYTES - std::mem::size_of::<Header>()],
        };
        let n = out.body.len();
        out.body.copy_from_slice(&message[..n]);
        self.seq += 1;
        self.output.publish(out, self.seq, self.seq)?;
        Ok(())
    }

    fn receive(&mut self, into: &mut [u8], timeout: Duration) -> anyhow::Result<bool> {
        let deadline = Instant::now() + timeout;
        loop {
            let mut got = false;
            self.input.receive_each(|m| {
                into[..m.body.len()].copy_from_slice(&m.body);
                got = true;
            })?;
            if got {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            self.input.wait(deadline - now)?;
        }
    }
}

// ---- raw iceoryx2 slices of any size -------------------------------------------------------

type SlicePublisher =
    iceoryx2::port::publisher::Publisher<iceoryx2::prelude::ipc::Service, [u8], ()>;
type SliceSubscriber =
    iceoryx2::port::subscriber::Subscriber<iceoryx2::prelude::ipc::Service, [u8], ()>;

struct SliceHop {
    _node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    publisher: SlicePublisher,
    subscriber: SliceSubscriber,
    next_bell: Doorbell,
    own_bell: Doorbell,
    seen: u32,
    size: usize,
}

impl SliceHop {
    fn open(args: &StageArgs, size: usize) -> anyhow::Result<Self> {
        use iceoryx2::prelude::*;
        let config_dir = args
            .config_dir
            .clone()
            .context("the slice transport needs --config-dir")?;
        let config = voliro_runtime::bus::load_iceoryx2_config(&config_dir.join("iceoryx2.toml"))?;
        let node = NodeBuilder::new()
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| anyhow::anyhow!("node: {e:?}"))?;
        let name = |i: usize| format!("voliro/bench/{}/slice/{size}/{i}", args.ring);
        let service = |i: usize| -> anyhow::Result<_> {
            node.service_builder(&ServiceName::new(&name(i)).map_err(|e| anyhow::anyhow!("{e:?}"))?)
                .publish_subscribe::<[u8]>()
                .max_publishers(2)
                .max_subscribers(2)
                .subscriber_max_buffer_size(4)
                .history_size(0)
                .enable_safe_overflow(true)
                .open_or_create()
                .map_err(|e| anyhow::anyhow!("service {}: {e:?}", name(i)))
        };
        let next = (args.index + 1) % args.stages;
        let publisher = service(next)?
            .publisher_builder()
            .initial_max_slice_len(size)
            .create()
            .map_err(|e| anyhow::anyhow!("publisher: {e:?}"))?;
        let subscriber = service(args.index)?
            .subscriber_builder()
            .buffer_size(4)
            .create()
            .map_err(|e| anyhow::anyhow!("subscriber: {e:?}"))?;
        let next_bell = Doorbell::open(&name(next))?;
        let own_bell = Doorbell::open(&name(args.index))?;
        let seen = own_bell.seq();
        Ok(Self {
            _node: node,
            publisher,
            subscriber,
            next_bell,
            own_bell,
            seen,
            size,
        })
    }
}

impl Hop for SliceHop {
    fn send(&mut self, message: &[u8]) -> anyhow::Result<()> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(self.size)
            .map_err(|e| anyhow::anyhow!("loan: {e:?}"))?;
        // The message (its first `size` bytes if the sample is smaller; kind and cycle are in
        // the first 16) is written in place; the rest of the sample is left as it is, so that
        // what is timed is the transport (which copies nothing, whatever the size), not a
        // producer filling kilobytes.
        for (to, from) in sample.payload_mut().iter_mut().zip(message) {
            to.write(*from);
        }
        // SAFETY: the receiver reads only the first min(size, message.len()) bytes, written
        // above; the rest is shared memory of the publisher's pool, never read.
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
        self.next_bell.ring();
        Ok(())
    }

    fn receive(&mut self, into: &mut [u8], timeout: Duration) -> anyhow::Result<bool> {
        let deadline = Instant::now() + timeout;
        loop {
            self.seen = self.own_bell.seq();
            if let Some(sample) = self
                .subscriber
                .receive()
                .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
            {
                let n = into.len().min(sample.payload().len()).min(self.size);
                into[..n].copy_from_slice(&sample.payload()[..n]);
                return Ok(true);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            self.own_bell.wait(self.seen, deadline - now);
        }
    }
}

/// Removes what a ring's stages left behind (the futex file, the sockets).
pub fn clean_up(ring: &str, stages: usize) {
    let _ = std::fs::remove_file(futex_path(ring));
    for i in 0..stages {
        let _ = std::fs::remove_file(uds_path(ring, i));
    }
}

/// Whether `path` names an existing directory with an iceoryx2.toml (the stack transports).
pub fn has_iceoryx2_config(path: &Path) -> bool {
    path.join("iceoryx2.toml").is_file()
}
