//! A client of SUMO's TraCI protocol (TCP, one client): version check, simulation steps,
//! variable subscriptions, get and set commands of any domain, and closing.
//!
//! Why not the `traci-rs` crate (0.2.0): it ports all of the C++ `TraCIAPI`, but its socket
//! has no timeout (a SUMO that hangs hangs the caller), it allocates whatever length a
//! message claims, and it is EPL-2.0 where this workspace is MIT/Apache-2.0. Co-simulation
//! needs a dozen commands; they are here, each read checked against its message.

pub mod wire;

pub use wire::{Value, WireError};

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;
use wire::{Reader, Writer};

/// Command identifiers.
pub mod cmd {
    pub const GET_VERSION: u8 = 0x00;
    pub const SIMULATION_STEP: u8 = 0x02;
    pub const SET_ORDER: u8 = 0x03;
    pub const CLOSE: u8 = 0x7F;
}

/// Variable identifiers (SUMO's `traci/constants.py`, 1.28).
pub mod var {
    pub const ID_LIST: u8 = 0x00;
    pub const LANE_EDGE_ID: u8 = 0x31;
    pub const LANE_LINKS: u8 = 0x33;
    pub const SPEED: u8 = 0x40;
    pub const MAX_SPEED: u8 = 0x41;
    pub const POSITION: u8 = 0x42;
    pub const ANGLE: u8 = 0x43;
    pub const LENGTH: u8 = 0x44;
    pub const WIDTH: u8 = 0x4d;
    pub const SHAPE: u8 = 0x4e;
    pub const TYPE: u8 = 0x4f;
    pub const ROAD_ID: u8 = 0x50;
    pub const LANE_ID: u8 = 0x51;
    /// The lane count of an edge; a vehicle's lane index.
    pub const LANE_INDEX: u8 = 0x52;
    pub const EDGES: u8 = 0x54;
    pub const TIME: u8 = 0x66;
    pub const ACCELERATION: u8 = 0x72;
    pub const DEPARTED_VEHICLES_IDS: u8 = 0x74;
    pub const ARRIVED_VEHICLES_IDS: u8 = 0x7a;
    pub const MIN_EXPECTED_VEHICLES: u8 = 0x7d;
    pub const COLLIDING_VEHICLES_IDS: u8 = 0x81;
    /// Set on a vehicle: remove it (the simulation domain reads 0x81 as colliding ids).
    pub const REMOVE: u8 = 0x81;
    /// Set on a vehicle: add it with every departure parameter.
    pub const ADD_FULL: u8 = 0x85;
    pub const SPEED_MODE: u8 = 0xb3;
    pub const LANE_CHANGE_MODE: u8 = 0xb6;
    /// A vehicle's speed limit: its lane's times its speed factor.
    pub const ALLOWED_SPEED: u8 = 0xb7;
}

/// The object kinds TraCI addresses, each with its get, set and subscribe commands (the
/// answers are the command plus 0x10).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Domain {
    Lane,
    Vehicle,
    Route,
    Edge,
    Simulation,
}

impl Domain {
    fn get(self) -> u8 {
        match self {
            Domain::Lane => 0xa3,
            Domain::Vehicle => 0xa4,
            Domain::Route => 0xa6,
            Domain::Edge => 0xaa,
            Domain::Simulation => 0xab,
        }
    }

    fn set(self) -> u8 {
        self.get() + 0x20
    }

    fn subscribe(self) -> u8 {
        self.get() + 0x30
    }

    pub fn name(self) -> &'static str {
        match self {
            Domain::Lane => "lane",
            Domain::Vehicle => "vehicle",
            Domain::Route => "route",
            Domain::Edge => "edge",
            Domain::Simulation => "simulation",
        }
    }
}

/// The oldest TraCI API this client speaks (SUMO 1.8's is 21; 1.28's is 22).
pub const MIN_API_VERSION: i32 = 21;

/// Messages from SUMO longer than this are refused (a lane shape or an id list of a large
/// network is a few hundred kilobytes).
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;

#[derive(Debug, thiserror::Error)]
pub enum TraciError {
    #[error("cannot connect to SUMO at {addr}: {source}")]
    Connect {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("{command}: SUMO did not answer within {timeout:?}")]
    Timeout { command: String, timeout: Duration },
    #[error("{command}: the connection to SUMO was lost: {source}")]
    Io {
        command: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{command}: SUMO closed the connection (did it exit?)")]
    Closed { command: String },
    #[error("{command}: not a TraCI answer: {detail}")]
    Protocol { command: String, detail: String },
    #[error("{command}: SUMO refused it: {description}")]
    Refused {
        command: String,
        description: String,
    },
    #[error("{command}: {error}")]
    Wire {
        command: String,
        #[source]
        error: WireError,
    },
    #[error("SUMO {sumo} speaks TraCI API {found}; this client needs {MIN_API_VERSION} or later")]
    Version { found: i32, sumo: String },
}

/// One object's subscribed variables after a step.
#[derive(Clone, Debug, PartialEq)]
pub struct Subscription {
    pub domain_response: u8,
    pub object_id: String,
    /// (variable, value); a variable SUMO could not give is left out.
    pub values: Vec<(u8, Value)>,
}

impl Subscription {
    pub fn value(&self, variable: u8) -> Option<&Value> {
        self.values
            .iter()
            .find(|(v, _)| *v == variable)
            .map(|(_, value)| value)
    }
}

/// A connection to one SUMO server.
pub struct Client {
    stream: TcpStream,
    timeout: Duration,
}

impl Client {
    /// Connects, with `timeout` for the connection and for every answer after it.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Client, TraciError> {
        let connect = |source| TraciError::Connect { addr, source };
        let stream = TcpStream::connect_timeout(&addr, timeout).map_err(connect)?;
        // Every call waits for its answer: Nagle's algorithm would only add delay.
        stream.set_nodelay(true).map_err(connect)?;
        stream.set_read_timeout(Some(timeout)).map_err(connect)?;
        stream.set_write_timeout(Some(timeout)).map_err(connect)?;
        Ok(Client { stream, timeout })
    }

    /// Changes how long each answer may take from now on.
    pub fn set_timeout(&mut self, timeout: Duration) -> Result<(), TraciError> {
        let io = |source| TraciError::Io {
            command: "setting the socket's timeout".into(),
            source,
        };
        self.stream.set_read_timeout(Some(timeout)).map_err(io)?;
        self.stream.set_write_timeout(Some(timeout)).map_err(io)?;
        self.timeout = timeout;
        Ok(())
    }

    /// The TraCI API version and SUMO's version string, refused below [`MIN_API_VERSION`].
    pub fn version(&mut self) -> Result<(i32, String), TraciError> {
        let command = "getVersion".to_string();
        let answer = self.exchange(&command, cmd::GET_VERSION, &[])?;
        let mut r = Reader::new(&answer);
        let parsed = (|| -> Result<(u8, i32, String), WireError> {
            r.length()?;
            Ok((r.u8()?, r.i32()?, r.string()?))
        })();
        let (id, api, sumo) = parsed.map_err(|error| TraciError::Wire {
            command: command.clone(),
            error,
        })?;
        if id != cmd::GET_VERSION {
            return Err(protocol(&command, format!("answer 0x{id:02x}")));
        }
        if api < MIN_API_VERSION {
            return Err(TraciError::Version { found: api, sumo });
        }
        Ok((api, sumo))
    }

    pub fn set_order(&mut self, order: i32) -> Result<(), TraciError> {
        self.exchange("setOrder", cmd::SET_ORDER, &order.to_be_bytes())?;
        Ok(())
    }

    /// Runs the simulation to `until_s` (0: one step) and returns every subscription's values.
    pub fn step(&mut self, until_s: f64) -> Result<Vec<Subscription>, TraciError> {
        let command = format!("simulationStep({until_s})");
        let answer = self.exchange(&command, cmd::SIMULATION_STEP, &until_s.to_be_bytes())?;
        let mut r = Reader::new(&answer);
        let wire = |error| TraciError::Wire {
            command: command.clone(),
            error,
        };
        let count = r.i32().map_err(wire)?;
        let count = usize::try_from(count)
            .map_err(|_| protocol(&command, format!("{count} subscriptions")))?;
        let mut out = Vec::with_capacity(count.min(answer.len()));
        for _ in 0..count {
            out.push(read_subscription(&mut r).map_err(wire)?);
        }
        Ok(out)
    }

    /// Variable `variable` of object `id` in `domain`.
    pub fn get(&mut self, domain: Domain, variable: u8, id: &str) -> Result<Value, TraciError> {
        self.get_with(domain, variable, id, None)
    }

    /// A variable that takes a parameter.
    pub fn get_with(
        &mut self,
        domain: Domain,
        variable: u8,
        id: &str,
        parameter: Option<&Value>,
    ) -> Result<Value, TraciError> {
        let command = format!("{}.get 0x{variable:02x} of {id:?}", domain.name());
        let mut w = Writer::default();
        w.u8(variable).string(id);
        if let Some(p) = parameter {
            w.value(p);
        }
        let answer = self.exchange(&command, domain.get(), &w.bytes)?;
        let mut r = Reader::new(&answer);
        let parsed = (|| -> Result<(u8, u8, String, Value), WireError> {
            r.length()?;
            Ok((r.u8()?, r.u8()?, r.string()?, r.value()?))
        })();
        let (response, var, object, value) = parsed.map_err(|error| TraciError::Wire {
            command: command.clone(),
            error,
        })?;
        if response != domain.get() + 0x10 || var != variable || object != id {
            return Err(protocol(
                &command,
                format!("answer 0x{response:02x} for 0x{var:02x} of {object:?}"),
            ));
        }
        Ok(value)
    }

    /// Sets variable `variable` of object `id` in `domain`.
    pub fn set(
        &mut self,
        domain: Domain,
        variable: u8,
        id: &str,
        value: &Value,
    ) -> Result<(), TraciError> {
        let command = format!("{}.set 0x{variable:02x} of {id:?}", domain.name());
        let mut w = Writer::default();
        w.u8(variable).string(id).value(value);
        self.exchange(&command, domain.set(), &w.bytes)?;
        Ok(())
    }

    /// Subscribes to `variables` of object `id` for the whole simulation; returns their
    /// current values.
    pub fn subscribe(
        &mut self,
        domain: Domain,
        id: &str,
        variables: &[u8],
    ) -> Result<Subscription, TraciError> {
        let command = format!("{}.subscribe {id:?}", domain.name());
        let count = u8::try_from(variables.len())
            .map_err(|_| protocol(&command, "more than 255 variables".into()))?;
        let mut w = Writer::default();
        // Begin and end of the subscription: SUMO's "from now to the end" values.
        w.f64(-1_073_741_824.0)
            .f64(1_073_741_824.0)
            .string(id)
            .u8(count);
        for v in variables {
            w.u8(*v);
        }
        let answer = self.exchange(&command, domain.subscribe(), &w.bytes)?;
        let sub =
            read_subscription(&mut Reader::new(&answer)).map_err(|error| TraciError::Wire {
                command: command.clone(),
                error,
            })?;
        if sub.domain_response != domain.subscribe() + 0x10 || sub.object_id != id {
            return Err(protocol(
                &command,
                format!(
                    "answer 0x{:02x} for {:?}",
                    sub.domain_response, sub.object_id
                ),
            ));
        }
        Ok(sub)
    }

    /// Adds vehicle `id` on route `route_id` of type `type_id`, departing at `depart` (SUMO's
    /// depart values: "now", a time) at `depart_speed` ("max", "0", a speed).
    pub fn add_vehicle(
        &mut self,
        id: &str,
        route_id: &str,
        type_id: &str,
        depart: &str,
        depart_speed: &str,
    ) -> Result<(), TraciError> {
        let text = |s: &str| Value::Str(s.to_string());
        let parameters = Value::Compound(vec![
            text(route_id),
            text(type_id),
            text(depart),
            text("first"),
            text("base"),
            text(depart_speed),
            text("current"),
            text("max"),
            text("current"),
            text(""),
            text(""),
            text(""),
            Value::Int(0),
            Value::Int(0),
        ]);
        self.set(Domain::Vehicle, var::ADD_FULL, id, &parameters)
    }

    /// Removes vehicle `id` from the simulation (SUMO's "vaporized").
    pub fn remove_vehicle(&mut self, id: &str) -> Result<(), TraciError> {
        const VAPORIZED: i8 = 3;
        self.set(Domain::Vehicle, var::REMOVE, id, &Value::Byte(VAPORIZED))
    }

    /// Ends the simulation: SUMO writes its outputs and exits.
    pub fn close(mut self) -> Result<(), TraciError> {
        self.exchange("close", cmd::CLOSE, &[])?;
        Ok(())
    }

    /// Sends one command and returns what follows its status answer.
    fn exchange(&mut self, command: &str, id: u8, content: &[u8]) -> Result<Vec<u8>, TraciError> {
        let mut message = Writer::default();
        let short = content.len() + 2;
        match u8::try_from(short) {
            Ok(len) => message.u8(len),
            Err(_) => message.u8(0).i32(frame_len(short + 4)),
        };
        message.u8(id);
        message.bytes.extend_from_slice(content);
        let mut framed = Vec::with_capacity(message.bytes.len() + 4);
        framed.extend_from_slice(&frame_len(message.bytes.len() + 4).to_be_bytes());
        framed.extend_from_slice(&message.bytes);
        self.stream
            .write_all(&framed)
            .map_err(|e| self.io(command, e))?;
        let answer = self.receive(command)?;
        let mut r = Reader::new(&answer);
        let status = (|| -> Result<(u8, u8, String), WireError> {
            r.length()?;
            Ok((r.u8()?, r.u8()?, r.string()?))
        })();
        let (answered, result, description) = status.map_err(|error| TraciError::Wire {
            command: command.to_string(),
            error,
        })?;
        if answered != id {
            return Err(protocol(
                command,
                format!("status for command 0x{answered:02x}"),
            ));
        }
        if result != 0 {
            return Err(TraciError::Refused {
                command: command.to_string(),
                description: if description.is_empty() {
                    format!("result 0x{result:02x}")
                } else {
                    description
                },
            });
        }
        Ok(answer[r.position()..].to_vec())
    }

    fn receive(&mut self, command: &str) -> Result<Vec<u8>, TraciError> {
        let mut header = [0u8; 4];
        self.stream
            .read_exact(&mut header)
            .map_err(|e| self.io(command, e))?;
        let total = u32::from_be_bytes(header) as usize;
        if !(4..=MAX_MESSAGE_BYTES).contains(&total) {
            return Err(protocol(command, format!("a message of {total} bytes")));
        }
        let mut body = vec![0u8; total - 4];
        self.stream
            .read_exact(&mut body)
            .map_err(|e| self.io(command, e))?;
        Ok(body)
    }

    fn io(&self, command: &str, source: std::io::Error) -> TraciError {
        let command = command.to_string();
        match source.kind() {
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut => TraciError::Timeout {
                command,
                timeout: self.timeout,
            },
            std::io::ErrorKind::UnexpectedEof
            | std::io::ErrorKind::ConnectionReset
            | std::io::ErrorKind::BrokenPipe
            | std::io::ErrorKind::ConnectionAborted => TraciError::Closed { command },
            _ => TraciError::Io { command, source },
        }
    }
}

fn frame_len(n: usize) -> i32 {
    i32::try_from(n).unwrap_or(i32::MAX)
}

fn protocol(command: &str, detail: String) -> TraciError {
    TraciError::Protocol {
        command: command.to_string(),
        detail,
    }
}

fn read_subscription(r: &mut Reader<'_>) -> Result<Subscription, WireError> {
    r.length()?;
    let domain_response = r.u8()?;
    let object_id = r.string()?;
    let count = r.u8()?;
    let mut values = Vec::with_capacity(usize::from(count));
    for _ in 0..count {
        let variable = r.u8()?;
        let status = r.u8()?;
        let value = r.value()?;
        // A failed variable carries its error text instead of a value.
        if status == 0 {
            values.push((variable, value));
        }
    }
    Ok(Subscription {
        domain_response,
        object_id,
        values,
    })
}
