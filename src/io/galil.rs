//! Galil DMC motion controller: a client that implements [`MotionController`]
//! over TCP (or any byte stream: a serial port, a test pipe) and a simulator
//! that speaks the same subset on loopback. Protocol facts from
//! `shared/reference/PROTOCOLS.md`: ASCII commands ending in CR; an accepted
//! command answers `:`, a rejected one `?`; a command with data answers the
//! data, CR LF, then `:`; after `?`, `TC1` returns the error code and text.
//!
//! Axes A, B, C carry the rails' x, y, z (metres in the engine, encoder
//! counts at the controller, converted with counts-per-metre from
//! calibration). Every motion target is checked against the configured
//! workspace before anything is sent: a target outside is an
//! [`Error::Workspace`] and the controller sees nothing.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::error::{Error, Result};
use crate::track::motion::{MotionController, RailsConfig};

const AXES: [char; 3] = ['A', 'B', 'C'];

/// A Galil client over a byte stream.
pub struct GalilClient<T: Read + Write> {
    cfg: RailsConfig,
    io: T,
    name: String,
    /// Reopens the stream after an I/O error (TCP: reconnects).
    reopen: Option<Box<dyn FnMut() -> std::io::Result<T> + Send>>,
    pub reconnects: u64,
}

impl GalilClient<TcpStream> {
    /// Connect over TCP and send the speeds and accelerations.
    pub fn connect(addr: SocketAddr, cfg: RailsConfig) -> Result<Self> {
        cfg.validate()?;
        let timeout = Duration::from_millis(cfg.timeout_ms.max(1));
        let open = move || -> std::io::Result<TcpStream> {
            let s = TcpStream::connect_timeout(&addr, timeout)?;
            s.set_read_timeout(Some(timeout))?;
            s.set_nodelay(true)?;
            Ok(s)
        };
        let name = format!("galil {addr}");
        let io = open().map_err(|e| Error::device(&name, format!("connect: {e}")))?;
        let mut c = GalilClient {
            cfg,
            io,
            name,
            reopen: Some(Box::new(open)),
            reconnects: 0,
        };
        c.setup()?;
        Ok(c)
    }
}

impl<T: Read + Write> GalilClient<T> {
    /// A client over an open stream (a serial port with its read timeout set).
    pub fn over(io: T, name: &str, cfg: RailsConfig) -> Result<Self> {
        cfg.validate()?;
        let mut c = GalilClient {
            cfg,
            io,
            name: name.into(),
            reopen: None,
            reconnects: 0,
        };
        c.setup()?;
        Ok(c)
    }

    fn setup(&mut self) -> Result<()> {
        let counts = |v: [f64; 3], k: [f64; 3]| {
            (0..3)
                .map(|i| format!("{}", (v[i] * k[i]).round() as i64))
                .collect::<Vec<_>>()
                .join(",")
        };
        let (sp, ac) = (
            counts(self.cfg.speed, self.cfg.counts_per_m),
            counts(self.cfg.accel, self.cfg.counts_per_m),
        );
        self.command(&format!("SP {sp}"))?;
        self.command(&format!("AC {ac}"))?;
        self.command(&format!("DC {ac}"))?;
        Ok(())
    }

    /// Send one command and return its data (empty for `:` alone). A `?`
    /// becomes an error carrying `TC1`'s text; silence past the timeout is an
    /// error naming the command.
    pub fn command(&mut self, cmd: &str) -> Result<String> {
        if cmd.len() > 500 || cmd.contains(['\r', '\n']) {
            return Err(Error::device(
                &self.name,
                format!("command {cmd:?} is not one line under 500 bytes"),
            ));
        }
        match self.exchange(cmd) {
            Ok(Reply::Ok(data)) => Ok(data),
            Ok(Reply::Rejected) => {
                let why = match self.exchange("TC1") {
                    Ok(Reply::Ok(t)) => t.trim().to_string(),
                    Ok(Reply::Rejected) => "TC1 rejected too".into(),
                    Err(e) => format!("TC1 failed: {e}"),
                };
                Err(Error::device(&self.name, format!("`{cmd}` rejected: {why}")))
            }
            Err(e) => {
                // The stream may be gone: reopen once for the next command.
                if let Some(reopen) = self.reopen.as_mut() {
                    if let Ok(io) = reopen() {
                        self.io = io;
                        self.reconnects += 1;
                    }
                }
                Err(e)
            }
        }
    }

    fn exchange(&mut self, cmd: &str) -> Result<Reply> {
        let name = self.name.clone();
        let err = |what: String| Error::device(&name, what);
        self.io
            .write_all(format!("{cmd}\r").as_bytes())
            .map_err(|e| err(format!("sending `{cmd}`: {e}")))?;
        let deadline = Instant::now() + Duration::from_millis(self.cfg.timeout_ms.max(1));
        let mut buf = Vec::new();
        let mut byte = [0u8; 1];
        loop {
            if Instant::now() > deadline {
                return Err(err(format!("no reply to `{cmd}` within {} ms", self.cfg.timeout_ms)));
            }
            match self.io.read(&mut byte) {
                Ok(0) => return Err(err(format!("connection closed while waiting for `{cmd}`"))),
                Ok(_) => {
                    let b = byte[0];
                    let at_start = buf.is_empty() || buf.ends_with(b"\n");
                    if at_start && (b == b':' || b == b'?') {
                        if b == b'?' {
                            return Ok(Reply::Rejected);
                        }
                        let text = String::from_utf8_lossy(&buf).trim_end().to_string();
                        return Ok(Reply::Ok(text));
                    }
                    buf.push(b);
                    if buf.len() > 4096 {
                        return Err(err(format!("reply to `{cmd}` runs past 4096 bytes without `:`")));
                    }
                }
                Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                    return Err(err(format!("no reply to `{cmd}` within {} ms", self.cfg.timeout_ms)));
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(err(format!("reading the reply to `{cmd}`: {e}"))),
            }
        }
    }

    fn parse_counts(&self, what: &str, text: &str) -> Result<[f64; 3]> {
        let v: Vec<f64> = text
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| Error::device(&self.name, format!("`{what}` answered {text:?}, not numbers")))?;
        if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
            return Err(Error::device(
                &self.name,
                format!("`{what}` answered {text:?}, not three values"),
            ));
        }
        Ok([v[0], v[1], v[2]])
    }
}

enum Reply {
    Ok(String),
    Rejected,
}

impl<T: Read + Write> MotionController for GalilClient<T> {
    fn move_to(&mut self, target: [f64; 3]) -> Result<()> {
        self.cfg.workspace.check(target)?;
        let c: Vec<String> = (0..3)
            .map(|i| format!("{}", (target[i] * self.cfg.counts_per_m[i]).round() as i64))
            .collect();
        self.command(&format!("PA {}", c.join(",")))?;
        self.command("BG ABC")?;
        Ok(())
    }

    fn position(&mut self) -> Result<[f64; 3]> {
        let t = self.command("TP")?;
        let c = self.parse_counts("TP", &t)?;
        Ok([0, 1, 2].map(|i| c[i] / self.cfg.counts_per_m[i]))
    }

    fn in_motion(&mut self) -> Result<bool> {
        let t = self.command("MG _BGA,_BGB,_BGC")?;
        let c = self.parse_counts("MG _BGA,_BGB,_BGC", &t.replace(' ', ","))?;
        Ok(c.iter().any(|&x| x != 0.0))
    }

    fn set_output(&mut self, bit: u8, on: bool) -> Result<()> {
        self.command(&format!("{} {bit}", if on { "SB" } else { "CB" }))?;
        Ok(())
    }

    fn stop(&mut self) -> Result<()> {
        self.command("ST ABC")?;
        Ok(())
    }

    fn abort(&mut self) -> Result<()> {
        self.command("AB")?;
        Ok(())
    }
}

/// One simulated axis: trapezoidal moves from `from` to `to` starting at `t0`.
#[derive(Clone, Debug, Default)]
struct Axis {
    from: f64,
    to: f64,
    t0: Option<Instant>,
    speed: f64,
    accel: f64,
    decel: f64,
    target: f64,
}

impl Axis {
    /// Position (counts) and whether moving, `dt` seconds after the start.
    fn at(&self, now: Instant) -> (f64, bool) {
        let Some(t0) = self.t0 else { return (self.from, false) };
        // Symmetric profile at the smaller of AC and DC (counts, counts/s, counts/s²).
        let (v, a) = (self.speed.max(1.0), self.accel.min(self.decel).max(1.0));
        let t = now.duration_since(t0).as_secs_f64();
        let (s, moving) = crate::track::schedule::trapezoid(self.to - self.from, v, a, t);
        (self.from + s, moving)
    }
}

/// Faults the simulator can play, to test that every fault ends in a safe stop.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Faults {
    /// `MG _BGx` answers 1 for ever: an axis that never settles.
    pub never_settle: bool,
    /// After the first move begins, the reply to the next command stops
    /// mid-line and that connection goes silent (once).
    pub cut_reply_mid_move: bool,
    /// The connection is dropped right after the first `BG` is acknowledged (once).
    pub drop_mid_move: bool,
}

/// The simulator's state, shared with tests.
#[derive(Debug, Default)]
pub struct SimState {
    axes: [Axis; 3],
    pub faults: Faults,
    /// A move has begun since the start.
    moved: bool,
    /// The command lines received, in order (the newest `recent::KEEP` at least).
    pub log: Vec<String>,
    /// Output bits set.
    pub outputs: u64,
    /// Answer nothing (a controller that has gone silent).
    pub silent: bool,
    last_error: Option<(u32, &'static str)>,
}

/// A Galil simulator on loopback.
pub struct GalilSim {
    pub addr: SocketAddr,
    pub state: Arc<Mutex<SimState>>,
}

impl GalilSim {
    /// Listen on 127.0.0.1 (port 0: any free port); one thread per connection.
    pub fn start(port: u16) -> Result<Self> {
        Self::with_faults(port, Faults::default())
    }

    /// [`GalilSim::start`], playing `faults`.
    pub fn with_faults(port: u16, faults: Faults) -> Result<Self> {
        let l = TcpListener::bind(("127.0.0.1", port)).map_err(|e| Error::device("galil-sim", format!("bind: {e}")))?;
        let addr = l.local_addr().map_err(|e| Error::device("galil-sim", e.to_string()))?;
        let state = Arc::new(Mutex::new(SimState {
            faults,
            ..Default::default()
        }));
        let st = state.clone();
        std::thread::spawn(move || {
            for conn in l.incoming().flatten() {
                let st = st.clone();
                std::thread::spawn(move || serve(conn, st));
            }
        });
        Ok(GalilSim { addr, state })
    }

    /// Positions of the axes now, counts.
    pub fn positions(&self) -> [f64; 3] {
        let s = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let now = Instant::now();
        [0, 1, 2].map(|i| s.axes[i].at(now).0)
    }
}

fn serve(mut conn: TcpStream, st: Arc<Mutex<SimState>>) {
    let mut line = Vec::new();
    let mut buf = [0u8; 512];
    loop {
        let n = match conn.read(&mut buf) {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        for &b in &buf[..n] {
            if b != b'\r' {
                line.push(b);
                continue;
            }
            let cmd = String::from_utf8_lossy(&line).to_string();
            line.clear();
            let (reply, fault) = {
                let mut s = st.lock().unwrap_or_else(|p| p.into_inner());
                crate::recent::push_recent(&mut s.log, cmd.clone());
                if s.silent {
                    continue;
                }
                let cut = s.moved && s.faults.cut_reply_mid_move;
                let reply = execute(&mut s, &cmd);
                let is_bg = cmd.trim_start().to_ascii_uppercase().starts_with("BG");
                s.moved |= is_bg;
                let drop = is_bg && s.faults.drop_mid_move;
                if cut {
                    s.faults.cut_reply_mid_move = false;
                    (reply, Some(true))
                } else if drop {
                    s.faults.drop_mid_move = false;
                    (reply, Some(false))
                } else {
                    (reply, None)
                }
            };
            match fault {
                // Half the reply, no terminating `:`, then silence on this connection.
                Some(true) => {
                    let _ = conn.write_all(&reply.as_bytes()[..reply.len() / 2]);
                    while matches!(conn.read(&mut buf), Ok(n) if n > 0) {}
                    return;
                }
                Some(false) => {
                    let _ = conn.write_all(reply.as_bytes());
                    return;
                }
                None => {}
            }
            if conn.write_all(reply.as_bytes()).is_err() {
                return;
            }
        }
    }
}

fn axis_list(arg: &str) -> Option<Vec<usize>> {
    let arg = arg.trim();
    if arg.is_empty() {
        return Some(vec![0, 1, 2]);
    }
    arg.chars()
        .map(|c| AXES.iter().position(|&a| a == c.to_ascii_uppercase()))
        .collect()
}

/// One command line (`;`-joined commands answered in turn).
fn execute(s: &mut SimState, line: &str) -> String {
    let mut out = String::new();
    for cmd in line.split(';') {
        match run_one(s, cmd.trim()) {
            Ok(data) if data.is_empty() => out.push(':'),
            Ok(data) => {
                out.push_str(&data);
                out.push_str("\r\n:");
            }
            Err(e) => {
                s.last_error = Some(e);
                out.push('?');
                break;
            }
        }
    }
    out
}

fn run_one(s: &mut SimState, cmd: &str) -> std::result::Result<String, (u32, &'static str)> {
    const UNRECOGNISED: (u32, &str) = (1, "Unrecognized command");
    const BAD_ARG: (u32, &str) = (6, "Number out of range");
    const MOVING: (u32, &str) = (7, "Command not valid while running");
    let now = Instant::now();
    let (op, arg) = cmd.split_at(cmd.len().min(2));
    let nums = |arg: &str| -> std::result::Result<Vec<Option<f64>>, (u32, &'static str)> {
        arg.split(',')
            .map(|x| {
                let x = x.trim();
                if x.is_empty() {
                    Ok(None)
                } else {
                    x.parse::<f64>().ok().filter(|v| v.is_finite()).map(Some).ok_or(BAD_ARG)
                }
            })
            .collect()
    };
    match op.to_ascii_uppercase().as_str() {
        "TC" if arg.trim() == "1" => Ok(match s.last_error.take() {
            Some((c, t)) => format!("{c} {t}"),
            None => "0".into(),
        }),
        "SP" | "AC" | "DC" | "PA" => {
            let v = nums(arg)?;
            if v.len() > 3 || v.is_empty() {
                return Err(BAD_ARG);
            }
            let op = op.to_ascii_uppercase();
            for (i, x) in v.iter().enumerate() {
                let Some(x) = *x else { continue };
                let a = &mut s.axes[i];
                match op.as_str() {
                    "SP" | "AC" | "DC" if x <= 0.0 => return Err(BAD_ARG),
                    "SP" => a.speed = x,
                    "AC" => a.accel = x,
                    "DC" => a.decel = x,
                    _ => {
                        if a.at(now).1 {
                            return Err(MOVING);
                        }
                        a.target = x;
                    }
                }
            }
            Ok(String::new())
        }
        "BG" => {
            let axes = axis_list(arg).ok_or(UNRECOGNISED)?;
            for i in axes {
                let a = &mut s.axes[i];
                let (p, moving) = a.at(now);
                if moving {
                    return Err(MOVING);
                }
                *a = Axis {
                    from: p,
                    to: a.target,
                    t0: Some(now),
                    ..a.clone()
                };
            }
            Ok(String::new())
        }
        "ST" | "AB" => {
            let axes = axis_list(arg).ok_or(UNRECOGNISED)?;
            for i in axes {
                let a = &mut s.axes[i];
                let p = a.at(now).0;
                *a = Axis {
                    from: p,
                    to: p,
                    t0: None,
                    target: p,
                    ..a.clone()
                };
            }
            Ok(String::new())
        }
        "TP" if arg.trim().is_empty() => Ok((0..3)
            .map(|i| format!("{}", s.axes[i].at(now).0.round() as i64))
            .collect::<Vec<_>>()
            .join(", ")),
        "SB" | "CB" => {
            let bit: u32 = arg.trim().parse().map_err(|_| BAD_ARG)?;
            if bit == 0 || bit > 63 {
                return Err(BAD_ARG);
            }
            if op.eq_ignore_ascii_case("SB") {
                s.outputs |= 1 << bit;
            } else {
                s.outputs &= !(1 << bit);
            }
            Ok(String::new())
        }
        "MG" => {
            let mut vals = Vec::new();
            for q in arg.split(',') {
                let q = q.trim();
                let i = q
                    .strip_prefix("_BG")
                    .and_then(|a| axis_list(a).filter(|v| v.len() == 1))
                    .ok_or(UNRECOGNISED)?[0];
                let moving = s.faults.never_settle && s.moved || s.axes[i].at(now).1;
                vals.push(if moving { "1.0000" } else { "0.0000" });
            }
            Ok(vals.join(" "))
        }
        _ => Err(UNRECOGNISED),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn client(sim: &GalilSim) -> GalilClient<TcpStream> {
        GalilClient::connect(sim.addr, RailsConfig::default()).unwrap()
    }

    #[test]
    fn a_move_completes_at_the_target() {
        let sim = GalilSim::start(0).unwrap();
        let mut c = client(&sim);
        c.move_to([0.2, 0.05, 0.1]).unwrap();
        assert!(c.in_motion().unwrap(), "the move has only begun");
        let t0 = Instant::now();
        while c.in_motion().unwrap() {
            assert!(t0.elapsed() < Duration::from_secs(3), "move never finished");
            std::thread::sleep(Duration::from_millis(10));
        }
        let p = c.position().unwrap();
        assert!((0..3).all(|i| (p[i] - [0.2, 0.05, 0.1][i]).abs() < 1e-4), "{p:?}");
        assert_eq!(sim.positions(), [8000.0, 2000.0, 4000.0]);
        // 0.2 m at 1.1 m/s with 4 m/s²: at least the trapezoid's time.
        assert!(t0.elapsed() >= Duration::from_millis(200));
        let log = sim.state.lock().unwrap().log.clone();
        assert!(log.contains(&"PA 8000,2000,4000".to_string()), "{log:?}");
        c.set_output(2, true).unwrap();
        assert_eq!(sim.state.lock().unwrap().outputs, 1 << 2);
        c.set_output(2, false).unwrap();
        assert_eq!(sim.state.lock().unwrap().outputs, 0);
    }

    #[test]
    fn a_rejected_command_carries_the_controllers_text() {
        let sim = GalilSim::start(0).unwrap();
        let mut c = client(&sim);
        let e = c.command("XYZZY").unwrap_err().to_string();
        assert!(e.contains("`XYZZY` rejected: 1 Unrecognized command"), "{e}");
        let e = c.command("SP -5").unwrap_err().to_string();
        assert!(e.contains("6 Number out of range"), "{e}");
        // The connection is still good.
        assert_eq!(c.command("TP").unwrap(), "0, 0, 0");
    }

    #[test]
    fn a_silent_controller_times_out() {
        let sim = GalilSim::start(0).unwrap();
        let mut c = GalilClient::connect(
            sim.addr,
            RailsConfig {
                timeout_ms: 100,
                ..Default::default()
            },
        )
        .unwrap();
        sim.state.lock().unwrap().silent = true;
        let t0 = Instant::now();
        let e = c.position().unwrap_err().to_string();
        assert!(e.contains("no reply to `TP` within 100 ms"), "{e}");
        assert!(t0.elapsed() < Duration::from_secs(2));
    }

    #[test]
    fn a_target_outside_the_workspace_sends_nothing() {
        let sim = GalilSim::start(0).unwrap();
        let mut c = client(&sim);
        let before = sim.state.lock().unwrap().log.len();
        for bad in [
            [1.5, 0.0, 0.1],
            [0.1, -0.5, 0.1],
            [0.1, 0.0, -0.01],
            [f64::NAN, 0.0, 0.0],
        ] {
            let e = c.move_to(bad).unwrap_err();
            assert!(matches!(e, Error::Workspace(_)), "{e}");
        }
        assert_eq!(
            sim.state.lock().unwrap().log.len(),
            before,
            "nothing may reach the controller"
        );
        // The boundary itself is inside.
        c.move_to([1.2, 0.35, 0.3]).unwrap();
    }

    #[test]
    fn bad_rail_settings_are_refused() {
        let sim = GalilSim::start(0).unwrap();
        let mut cfg = RailsConfig::default();
        cfg.speed[1] = 0.0;
        let e = GalilClient::connect(sim.addr, cfg).err().unwrap().to_string();
        assert!(e.contains("speed[1]"), "{e}");
        let mut cfg = RailsConfig::default();
        cfg.workspace.min[2] = 1.0;
        assert!(GalilClient::connect(sim.addr, cfg).is_err());
    }

    #[test]
    fn garbled_replies_are_errors() {
        // A "controller" that answers TP with text, over an in-memory stream.
        struct Fake(std::io::Cursor<Vec<u8>>, Vec<u8>);
        impl Read for Fake {
            fn read(&mut self, b: &mut [u8]) -> std::io::Result<usize> {
                self.0.read(b)
            }
        }
        impl Write for Fake {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.1.extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let replies = b":::hello, world\r\n:".to_vec();
        let mut c = GalilClient::over(
            Fake(std::io::Cursor::new(replies), Vec::new()),
            "fake",
            RailsConfig::default(),
        )
        .unwrap();
        let e = c.position().unwrap_err().to_string();
        assert!(e.contains("not numbers"), "{e}");
        // Then the stream ends: an error, not a hang or a panic.
        let e = c.position().unwrap_err().to_string();
        assert!(e.contains("closed"), "{e}");
    }
}
