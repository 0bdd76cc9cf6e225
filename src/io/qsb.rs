//! US Digital QSB-D quadrature-to-USB encoder interface (thesis section
//! 4.3.1: one per wheel, modulo-N count mode, one count per quadrature
//! cycle, about 80 messages per second), its simulator over a
//! pseudo-terminal pair, and wheel odometry with the calibration λ of
//! eq. 4.10.
//!
//! Protocol (`shared/reference/PROTOCOLS.md`; details marked unverified there
//! are settings here): 230400 baud 8N1; commands `R<reg>`, `W<reg><data>`,
//! `S<reg>` ending in CR LF; replies echo the command letter in lower case,
//! the register (2 hex), the value (8 hex), an optional timestamp (8 hex),
//! an optional `!`, then the end-of-response characters. Registers: `00`
//! quadrature mode, `03` counter mode (MDR0), `08` preset (modulo-N limit),
//! `0E` count, `15` end-of-response options, `14` firmware version.
//!
//! Garbage, partial lines and a vanished port never panic: each is a counted
//! error, and the next read reopens the port when it has gone.

use std::io::{Read, Write};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use serialport::SerialPort;

use crate::error::{Error, Result};

/// Registers this client uses.
pub mod reg {
    pub const QUADRATURE_MODE: u8 = 0x00;
    pub const COUNTER_MODE: u8 = 0x03;
    pub const PRESET: u8 = 0x08;
    pub const COUNT: u8 = 0x0E;
    pub const VERSION: u8 = 0x14;
    pub const END_OF_RESPONSE: u8 = 0x15;
}

/// Settings. The mode values are unverified against the official command
/// list (PROTOCOLS.md), so they are configuration, not constants.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QsbConfig {
    pub baud: u32,
    /// Modulo-N limit: counts run 0..N−1 (default 2^24).
    pub modulus: u32,
    /// Register 00 value for one count per quadrature cycle (x1; default 0).
    pub quadrature_x1: u32,
    /// Register 03 value for modulo-N counting (default 2, unverified).
    pub modulo_mode: u32,
    /// Register 15: LF | CR | timestamp (default 0x07).
    pub end_of_response: u32,
    /// Read timeout, milliseconds (default 200).
    pub timeout_ms: u64,
}

impl Default for QsbConfig {
    fn default() -> Self {
        QsbConfig {
            baud: 230_400,
            modulus: 1 << 24,
            quadrature_x1: 0,
            modulo_mode: 2,
            end_of_response: 0x07,
            timeout_ms: 200,
        }
    }
}

/// One parsed reply line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Reply {
    /// `r`, `w` or `s`.
    pub kind: char,
    pub register: u8,
    pub value: u32,
    /// The device's timestamp, when enabled.
    pub timestamp: Option<u32>,
}

/// Parse one line (without its end-of-response characters).
pub fn parse_reply(line: &str) -> std::result::Result<Reply, String> {
    let s: String = line.chars().filter(|c| *c != ' ').collect();
    let s = s.strip_suffix('!').unwrap_or(&s);
    let mut ch = s.chars();
    let kind = ch.next().ok_or("empty line")?;
    if !matches!(kind, 'r' | 'w' | 's') {
        return Err(format!("{line:?}: starts with {kind:?}, not r, w or s"));
    }
    let rest = ch.as_str();
    if !rest.is_ascii() || !(rest.len() == 10 || rest.len() == 18) {
        return Err(format!(
            "{line:?}: {} characters after {kind:?}, expected 10 (register, value) or 18 (with timestamp)",
            rest.len()
        ));
    }
    let hex = |a: &str| u32::from_str_radix(a, 16).map_err(|_| format!("{line:?}: {a:?} is not hex"));
    let register = hex(&rest[..2])? as u8;
    let value = hex(&rest[2..10])?;
    let timestamp = if rest.len() == 18 {
        Some(hex(&rest[10..])?)
    } else {
        None
    };
    Ok(Reply {
        kind,
        register,
        value,
        timestamp,
    })
}

/// Counted troubles.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct QsbStats {
    pub replies: u64,
    /// Lines that are not the protocol.
    pub garbage: u64,
    /// Bytes dropped from a line that ran too long without an end.
    pub overlong: u64,
    pub disconnects: u64,
    pub reconnects: u64,
}

/// A count with the host time it was read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    pub count: u32,
    pub device_time: Option<u32>,
    pub host_time: Instant,
}

type Opener = Box<dyn FnMut() -> Result<Box<dyn SerialPort>> + Send>;

/// The client.
pub struct QsbClient {
    cfg: QsbConfig,
    name: String,
    port: Option<Box<dyn SerialPort>>,
    open: Opener,
    line: Vec<u8>,
    streaming: bool,
    pub stats: QsbStats,
}

impl QsbClient {
    /// Open a device path (`/dev/ttyACM0`, a udev link by serial number).
    pub fn open_path(path: &str, cfg: QsbConfig) -> Result<Self> {
        let (p, baud, t) = (path.to_string(), cfg.baud, cfg.timeout_ms);
        let opener: Opener = Box::new(move || {
            serialport::new(&p, baud)
                .timeout(Duration::from_millis(t.max(1)))
                .open()
                .map_err(|e| Error::device(format!("qsb {p}"), format!("open: {e}")))
        });
        Self::with_opener(path, cfg, opener)
    }

    /// A client whose port comes from `open` (called again after the port vanishes).
    pub fn with_opener(name: &str, cfg: QsbConfig, mut open: Opener) -> Result<Self> {
        let port = open()?;
        let mut c = QsbClient {
            cfg,
            name: format!("qsb {name}"),
            port: Some(port),
            open,
            line: Vec::new(),
            streaming: false,
            stats: QsbStats::default(),
        };
        c.configure()?;
        Ok(c)
    }

    fn err(&self, what: impl Into<String>) -> Error {
        Error::device(&self.name, what)
    }

    fn send(&mut self, cmd: &str) -> Result<()> {
        let Some(p) = self.port.as_mut() else {
            return Err(self.err("port is closed"));
        };
        if let Err(e) = p.write_all(format!("{cmd}\r\n").as_bytes()).and_then(|_| p.flush()) {
            self.port = None;
            self.stats.disconnects += 1;
            return Err(self.err(format!("sending {cmd}: {e}")));
        }
        Ok(())
    }

    /// Modulo-N mode, one count per quadrature cycle, the end-of-response
    /// options; each write is checked against its echo.
    pub fn configure(&mut self) -> Result<()> {
        for (r, v) in [
            (reg::END_OF_RESPONSE, self.cfg.end_of_response),
            (reg::QUADRATURE_MODE, self.cfg.quadrature_x1),
            (reg::COUNTER_MODE, self.cfg.modulo_mode),
            (reg::PRESET, self.cfg.modulus.wrapping_sub(1)),
        ] {
            self.send(&format!("W{r:02X}{v:08X}"))?;
            let rep = self.expect('w', r)?;
            if rep.value != v {
                return Err(self.err(format!(
                    "register {r:02X}: wrote {v:08X}, device echoed {:08X}",
                    rep.value
                )));
            }
        }
        Ok(())
    }

    /// Read the count register once.
    pub fn read_count(&mut self) -> Result<Reading> {
        self.reconnect_if_needed()?;
        self.send(&format!("R{:02X}", reg::COUNT))?;
        let r = self.expect('r', reg::COUNT)?;
        Ok(Reading {
            count: r.value,
            device_time: r.timestamp,
            host_time: Instant::now(),
        })
    }

    /// Start streaming the count register.
    pub fn start_stream(&mut self) -> Result<()> {
        self.reconnect_if_needed()?;
        self.send(&format!("S{:02X}", reg::COUNT))?;
        self.streaming = true;
        Ok(())
    }

    /// The next streamed count (reopening, reconfiguring and restarting the
    /// stream first if the port has gone).
    pub fn next_reading(&mut self) -> Result<Reading> {
        self.reconnect_if_needed()?;
        let r = self.expect('s', reg::COUNT)?;
        Ok(Reading {
            count: r.value,
            device_time: r.timestamp,
            host_time: Instant::now(),
        })
    }

    fn reconnect_if_needed(&mut self) -> Result<()> {
        if self.port.is_some() {
            return Ok(());
        }
        let port = (self.open)()?;
        self.port = Some(port);
        self.line.clear();
        self.stats.reconnects += 1;
        self.configure()?;
        if self.streaming {
            self.send(&format!("S{:02X}", reg::COUNT))?;
        }
        Ok(())
    }

    /// Lines until one of `kind` for `register`; garbage is counted and skipped.
    fn expect(&mut self, kind: char, register: u8) -> Result<Reply> {
        let deadline = Instant::now() + Duration::from_millis(self.cfg.timeout_ms.max(1));
        loop {
            let line = self.next_line(deadline)?;
            match parse_reply(&line) {
                Ok(r) if r.kind == kind && r.register == register => {
                    self.stats.replies += 1;
                    return Ok(r);
                }
                // A streamed count while waiting for another reply: not garbage.
                Ok(r) if r.kind == 's' => self.stats.replies += 1,
                Ok(r) => {
                    self.stats.garbage += 1;
                    tracing::warn!(
                        "{}: unexpected reply {r:?} while waiting for {kind}{register:02X}",
                        self.name
                    );
                }
                Err(e) => {
                    self.stats.garbage += 1;
                    tracing::warn!("{}: garbage: {e}", self.name);
                }
            }
        }
    }

    fn next_line(&mut self, deadline: Instant) -> Result<String> {
        let mut buf = [0u8; 64];
        loop {
            if let Some(i) = self.line.iter().position(|&b| b == b'\r' || b == b'\n') {
                let l: Vec<u8> = self.line.drain(..=i).collect();
                let text = String::from_utf8_lossy(&l[..l.len() - 1]).to_string();
                if text.trim().is_empty() {
                    continue;
                }
                return Ok(text);
            }
            if self.line.len() > 128 {
                self.stats.overlong += self.line.len() as u64;
                self.stats.garbage += 1;
                self.line.clear();
            }
            if Instant::now() > deadline {
                return Err(self.err(format!("no complete reply within {} ms", self.cfg.timeout_ms)));
            }
            let Some(p) = self.port.as_mut() else {
                return Err(self.err("port is closed"));
            };
            match p.read(&mut buf) {
                Ok(0) => {
                    self.port = None;
                    self.stats.disconnects += 1;
                    return Err(self.err("port vanished (end of stream)"));
                }
                Ok(n) => self.line.extend_from_slice(&buf[..n]),
                Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    self.port = None;
                    self.stats.disconnects += 1;
                    return Err(self.err(format!("port vanished: {e}")));
                }
            }
        }
    }
}

/// Wheel odometry from a modulo-N count (eq. 4.10: d = λ E).
#[derive(Clone, Debug, PartialEq)]
pub struct Odometer {
    pub lambda: f64,
    pub modulus: u32,
    last: Option<u32>,
    /// Counts since the start, unwrapped.
    pub counts: i64,
}

impl Odometer {
    pub fn new(lambda: f64, modulus: u32) -> Self {
        Odometer {
            lambda,
            modulus: modulus.max(2),
            last: None,
            counts: 0,
        }
    }

    /// Take a reading; returns the distance travelled since the start, metres.
    /// Steps are unwrapped modulo N (a step of more than N/2 is read as a wrap
    /// the other way).
    pub fn update(&mut self, count: u32) -> f64 {
        let n = self.modulus as i64;
        let c = (count as i64).rem_euclid(n);
        if let Some(l) = self.last {
            let mut d = (c - l as i64).rem_euclid(n);
            if d > n / 2 {
                d -= n;
            }
            self.counts += d;
        }
        self.last = Some(c as u32);
        self.distance()
    }

    pub fn distance(&self) -> f64 {
        self.lambda * self.counts as f64
    }
}

/// λ by least squares through the origin from (distance m, counts) pairs
/// (eq. 4.10, one wheel; the thesis rolled AHR-1 over known distances).
pub fn calibrate_lambda(pairs: &[(f64, f64)]) -> Result<f64> {
    let (num, den) = pairs.iter().fold((0.0, 0.0), |(a, b), &(d, e)| (a + d * e, b + e * e));
    if pairs.is_empty() || !(den > 0.0) || !num.is_finite() {
        return Err(Error::Config(
            "encoder calibration needs at least one (distance, counts) pair with counts != 0".into(),
        ));
    }
    Ok(num / den)
}

/// The simulator's shared state.
#[derive(Debug, Default)]
pub struct QsbSimState {
    /// The count register (wrapped modulo the preset + 1 when written).
    pub count: u32,
    pub registers: [u32; 32],
    /// Bytes to send before the next reply (garbage injection).
    pub inject: Vec<u8>,
    /// Close the port (the device is unplugged).
    pub vanish: bool,
    /// The commands received, newest last (the newest `recent::KEEP` at least).
    pub log: Vec<String>,
    started: Option<Instant>,
}

/// A QSB-D simulator on the master side of a pseudo-terminal pair.
pub struct QsbSim {
    pub state: Arc<Mutex<QsbSimState>>,
}

impl QsbSim {
    /// Start one; returns it and the client's end of the pair. Streams at
    /// `rate_hz` (the thesis: about 80).
    pub fn start(rate_hz: f64) -> Result<(Self, Box<dyn SerialPort>)> {
        let (mut master, slave) =
            serialport::TTYPort::pair().map_err(|e| Error::device("qsb-sim", format!("pseudo-terminal: {e}")))?;
        master
            .set_timeout(Duration::from_millis(2))
            .map_err(|e| Error::device("qsb-sim", e.to_string()))?;
        let state = Arc::new(Mutex::new(QsbSimState {
            started: Some(Instant::now()),
            ..Default::default()
        }));
        let st = state.clone();
        std::thread::spawn(move || sim_loop(master, st, rate_hz));
        let mut slave: Box<dyn SerialPort> = Box::new(slave);
        slave
            .set_timeout(Duration::from_millis(20))
            .map_err(|e| Error::device("qsb-sim", e.to_string()))?;
        Ok((QsbSim { state }, slave))
    }
}

fn sim_loop(mut port: serialport::TTYPort, st: Arc<Mutex<QsbSimState>>, rate_hz: f64) {
    let mut line = Vec::new();
    let mut streaming: Option<u8> = None;
    let period = Duration::from_secs_f64(1.0 / rate_hz.max(1.0));
    let mut next = Instant::now();
    let mut buf = [0u8; 64];
    loop {
        let mut out = Vec::new();
        {
            let s = st.lock().unwrap_or_else(|p| p.into_inner());
            if s.vanish {
                return; // dropping the master end: the client's reads fail
            }
        }
        match port.read(&mut buf) {
            Ok(n) => line.extend_from_slice(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(_) => return,
        }
        while let Some(i) = line.iter().position(|&b| b == b'\r' || b == b'\n') {
            let l: Vec<u8> = line.drain(..=i).collect();
            let cmd = String::from_utf8_lossy(&l[..l.len() - 1]).trim().to_string();
            if cmd.is_empty() {
                continue;
            }
            let mut s = st.lock().unwrap_or_else(|p| p.into_inner());
            crate::recent::push_recent(&mut s.log, cmd.clone());
            if let Some(r) = sim_command(&mut s, &cmd, &mut streaming) {
                out.extend(std::mem::take(&mut s.inject));
                out.extend(r.into_bytes());
            }
        }
        if let Some(r) = streaming {
            if Instant::now() >= next {
                next += period;
                let mut s = st.lock().unwrap_or_else(|p| p.into_inner());
                out.extend(std::mem::take(&mut s.inject));
                out.extend(sim_reply(&s, 's', r).into_bytes());
            }
        }
        if !out.is_empty() && port.write_all(&out).is_err() {
            return;
        }
    }
}

fn sim_reply(s: &QsbSimState, kind: char, r: u8) -> String {
    let v = if r == reg::COUNT {
        s.count
    } else {
        s.registers[r as usize & 31]
    };
    let eor = s.registers[reg::END_OF_RESPONSE as usize];
    let ts = if eor & 4 != 0 {
        let ms = s.started.map_or(0, |t| t.elapsed().as_millis() as u32);
        format!("{ms:08X}")
    } else {
        String::new()
    };
    let end = match eor & 3 {
        1 => "\n",
        2 => "\r",
        _ => "\r\n",
    };
    format!("{kind}{r:02X}{v:08X}{ts}{end}")
}

fn sim_command(s: &mut QsbSimState, cmd: &str, streaming: &mut Option<u8>) -> Option<String> {
    let (op, rest) = cmd.split_at(1);
    let r = u8::from_str_radix(rest.get(..2)?, 16).ok()?;
    match op {
        "R" | "r" => Some(sim_reply(s, 'r', r)),
        "S" | "s" => {
            *streaming = Some(r);
            None
        }
        "W" | "w" => {
            let v = u32::from_str_radix(rest.get(2..10)?, 16).ok()?;
            if r == reg::COUNT {
                s.count = v;
            } else {
                s.registers[r as usize & 31] = v;
            }
            Some(sim_reply(s, 'w', r))
        }
        _ => None,
    }
}

impl QsbSim {
    /// Advance the count by `delta`, modulo the preset + 1.
    pub fn advance(&self, delta: i64) {
        let mut s = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let n = s.registers[reg::PRESET as usize] as i64 + 1;
        let n = if n <= 1 { 1 << 32 } else { n };
        s.count = (s.count as i64 + delta).rem_euclid(n) as u32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn client(rate: f64) -> (Arc<Mutex<Vec<QsbSim>>>, QsbClient) {
        let sims = Arc::new(Mutex::new(Vec::new()));
        let s2 = sims.clone();
        let open: Opener = Box::new(move || {
            let (sim, port) = QsbSim::start(rate)?;
            s2.lock().unwrap().push(sim);
            Ok(port)
        });
        let c = QsbClient::with_opener("sim", QsbConfig::default(), open).unwrap();
        (sims, c)
    }

    #[test]
    fn replies_parse_and_garbage_does_not() {
        assert_eq!(
            parse_reply("r0E000001F4").unwrap(),
            Reply {
                kind: 'r',
                register: 0x0E,
                value: 500,
                timestamp: None
            }
        );
        let r = parse_reply("s0E00FFFFFF0000A0B1!").unwrap();
        assert_eq!((r.value, r.timestamp), (0xFF_FFFF, Some(0xA0B1)));
        assert_eq!(parse_reply("r 0E 000001F4").unwrap().value, 500);
        for bad in [
            "",
            "x0E000001F4",
            "r0E0001F4",
            "r0EZZZZZZZZ",
            "r0E000001F4AB",
            "r0é00001F4",
        ] {
            assert!(parse_reply(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn configures_reads_and_streams_counts() {
        let (sims, mut c) = client(200.0);
        {
            let sims = sims.lock().unwrap();
            let log = sims[0].state.lock().unwrap().log.clone();
            assert_eq!(log, ["W1500000007", "W0000000000", "W0300000002", "W0800FFFFFF"]);
            sims[0].advance(1234);
        }
        let r = c.read_count().unwrap();
        assert_eq!(r.count, 1234);
        assert!(r.device_time.is_some(), "timestamps were enabled");
        c.start_stream().unwrap();
        let mut seen = Vec::new();
        for k in 0..5 {
            sims.lock().unwrap()[0].advance(10);
            let r = c.next_reading().unwrap();
            seen.push(r.count);
            assert!(r.count >= 1234 + 10 * k as u32, "{seen:?}");
        }
        assert!(seen.windows(2).all(|w| w[0] <= w[1]), "{seen:?}");
        // Modulo N: the count wraps at the preset.
        sims.lock().unwrap()[0].advance(-2000);
        let r = c.next_reading();
        let r = match r {
            Ok(r) if r.count > 1 << 23 => r,
            _ => c.next_reading().unwrap(),
        };
        assert!(r.count > (1 << 24) - 1000, "{}", r.count);
        assert_eq!(c.stats.garbage, 0);
    }

    #[test]
    fn garbage_and_partial_lines_are_counted_then_skipped() {
        let (sims, mut c) = client(100.0);
        sims.lock().unwrap()[0].advance(42);
        sims.lock().unwrap()[0].state.lock().unwrap().inject =
            b"\x00\xff!!garbage\r\nr0E00\r\nr0EXYZ0000000\n".to_vec();
        let r = c.read_count().unwrap();
        assert_eq!(r.count, 42);
        assert_eq!(c.stats.garbage, 3, "{:?}", c.stats);
        // An endless line without a terminator is dropped, not buffered forever.
        let mut junk = vec![b'7'; 300];
        junk.extend_from_slice(b"\r\n");
        sims.lock().unwrap()[0].state.lock().unwrap().inject = junk;
        assert_eq!(c.read_count().unwrap().count, 42);
        assert!(c.stats.overlong > 0, "{:?}", c.stats);
    }

    #[test]
    fn a_vanished_port_is_an_error_then_recovers() {
        let (sims, mut c) = client(100.0);
        c.start_stream().unwrap();
        c.next_reading().unwrap();
        sims.lock().unwrap()[0].state.lock().unwrap().vanish = true;
        // Reads fail once the simulator has dropped its end.
        let mut failed = false;
        for _ in 0..50 {
            if let Err(e) = c.next_reading() {
                assert!(
                    e.to_string().contains("vanished") || e.to_string().contains("no complete reply"),
                    "{e}"
                );
                if c.stats.disconnects > 0 {
                    failed = true;
                    break;
                }
            }
        }
        assert!(failed, "{:?}", c.stats);
        // The next read reopens (a new device), reconfigures and restarts the stream.
        sims.lock().unwrap().last().unwrap().advance(0);
        let r = c.next_reading().unwrap();
        assert_eq!(c.stats.reconnects, 1);
        assert_eq!(sims.lock().unwrap().len(), 2);
        let _ = r;
        let log = sims.lock().unwrap()[1].state.lock().unwrap().log.clone();
        assert_eq!(log.last().map(String::as_str), Some("S0E"));
    }

    #[test]
    fn odometry_unwraps_modulo_n_and_lambda_fits() {
        let mut o = Odometer::new(0.001, 1000);
        o.update(990);
        assert_eq!(o.update(10), 0.001 * 20.0); // wrapped forwards
        assert!((o.update(995) - 0.001 * 5.0).abs() < 1e-12); // and back
        let l = calibrate_lambda(&[(1.0, 2000.0), (2.0, 4000.0), (0.5, 1000.0)]).unwrap();
        assert!((l - 0.0005).abs() < 1e-15);
        assert!(calibrate_lambda(&[]).is_err());
        assert!(calibrate_lambda(&[(1.0, 0.0)]).is_err());
    }
}
