//! Where the run loop's encoder counts come from: the [`Odometry`] trait, the
//! QSB-D client reading the encoder simulator on a pseudo-terminal (fed the
//! source's own counts), and the same client on a serial port (a real QSB-D,
//! or a simulator another process serves on a pseudo-terminal).

use std::sync::{Arc, Mutex};

use crate::error::Result;
use crate::io::qsb::{QsbClient, QsbConfig, QsbSim};
use crate::io::source::DataFrame;

/// The wheel encoder's count for a frame.
pub trait Odometry {
    /// The count at the frame's capture (modulo the counter's N).
    fn count(&mut self, frame: &DataFrame) -> Result<u32>;
    /// Counted troubles, for the run's report.
    fn report(&self) -> serde_json::Value;
}

/// The QSB-D simulator on a pseudo-terminal, read through the real client:
/// the simulator holds the count the wheel has turned to (the frame's). A
/// frame without a count (a camera on a bench) leaves the wheel where it
/// was: the vehicle stands still, and the report counts those frames.
pub struct SimulatedQsb {
    client: QsbClient,
    sims: Arc<Mutex<Vec<QsbSim>>>,
    modulus: u32,
    standing: u64,
}

impl SimulatedQsb {
    /// Start the simulator and open the client on it (reopened if it vanishes).
    /// Start the simulator with a modulo-`modulus` counter and open the
    /// client on it (reopened if it vanishes).
    pub fn start(modulus: u32) -> Result<Self> {
        let sims = Arc::new(Mutex::new(Vec::new()));
        let s2 = sims.clone();
        let client = QsbClient::with_opener(
            "sim",
            QsbConfig {
                modulus,
                ..Default::default()
            },
            Box::new(move || {
                let (s, port) = QsbSim::start(80.0)?;
                s2.lock().unwrap_or_else(|e| e.into_inner()).push(s);
                Ok(port)
            }),
        )?;
        Ok(SimulatedQsb {
            client,
            sims,
            modulus,
            standing: 0,
        })
    }
}

impl Odometry for SimulatedQsb {
    fn count(&mut self, frame: &DataFrame) -> Result<u32> {
        match frame.encoder_counts {
            Some(counts) => {
                if let Some(s) = self.sims.lock().unwrap_or_else(|e| e.into_inner()).last() {
                    s.state.lock().unwrap_or_else(|e| e.into_inner()).count =
                        counts.rem_euclid(self.modulus as i64) as u32;
                }
            }
            None => self.standing += 1,
        }
        Ok(self.client.read_count()?.count)
    }

    fn report(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(&self.client.stats).unwrap_or_default();
        if let Some(m) = v.as_object_mut() {
            m.insert("frames_without_counts".into(), self.standing.into());
        }
        v
    }
}

/// A QSB-D on a serial port: the count it reads now (the frame's own count,
/// if it has one, is not used).
pub struct SerialQsb {
    client: QsbClient,
}

impl SerialQsb {
    /// Open `port` (`/dev/ttyUSB0`, or a pseudo-terminal's path) at `baud`,
    /// counting modulo `modulus`.
    pub fn open(port: &str, baud: u32, modulus: u32) -> Result<Self> {
        let cfg = QsbConfig {
            baud,
            modulus,
            ..Default::default()
        };
        Ok(SerialQsb {
            client: QsbClient::open_path(port, cfg)?,
        })
    }
}

impl Odometry for SerialQsb {
    fn count(&mut self, _: &DataFrame) -> Result<u32> {
        Ok(self.client.read_count()?.count)
    }

    fn report(&self) -> serde_json::Value {
        serde_json::to_value(&self.client.stats).unwrap_or_default()
    }
}
