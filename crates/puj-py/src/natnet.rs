//! `puj.drivers.natnet.decode`: the Rust NatNet decoder from Python (messages as dicts), and
//! `puj.io.NatNetSource`, the Rust NatNet source (a native device of the runner).

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};

use puj_drivers::natnet::{
    self, Analog, DataDescription, FrameOfData, LabeledMarker, Message, NatNetSource, RigidBody,
    RigidBodyDescription, SenderInfo, Version,
};
use puj_io::{Measurement, Shared, Source};

use crate::devices::PyNativeDevice;
use crate::error::io_err;
use crate::measurement::PyMeasurement;

type D<'py> = Bound<'py, PyDict>;

fn rigid_body<'py>(py: Python<'py>, b: &RigidBody) -> PyResult<D<'py>> {
    let d = PyDict::new(py);
    d.set_item("id", b.id)?;
    d.set_item("position", b.position)?;
    d.set_item("rotation", b.rotation)?;
    d.set_item("mean_error", b.mean_error)?;
    d.set_item("params", b.params)?;
    d.set_item("tracking_valid", b.tracking_valid())?;
    Ok(d)
}

fn marker<'py>(py: Python<'py>, m: &LabeledMarker) -> PyResult<D<'py>> {
    let d = PyDict::new(py);
    d.set_item("id", m.id)?;
    d.set_item("position", m.position)?;
    d.set_item("size", m.size)?;
    d.set_item("params", m.params)?;
    d.set_item("residual", m.residual)?;
    d.set_item("occluded", m.params & 1 != 0)?;
    Ok(d)
}

fn list<'py, T>(
    py: Python<'py>,
    items: &[T],
    f: impl Fn(Python<'py>, &T) -> PyResult<D<'py>>,
) -> PyResult<Bound<'py, PyList>> {
    let l = PyList::empty(py);
    for it in items {
        l.append(f(py, it)?)?;
    }
    Ok(l)
}

fn analog<'py>(py: Python<'py>, a: &Analog) -> PyResult<D<'py>> {
    let d = PyDict::new(py);
    d.set_item("id", a.id)?;
    d.set_item("channels", a.channels.clone())?;
    Ok(d)
}

fn frame<'py>(py: Python<'py>, f: &FrameOfData, d: &D<'py>) -> PyResult<()> {
    d.set_item("frame_number", f.frame_number)?;
    let sets = PyList::empty(py);
    for s in &f.marker_sets {
        let e = PyDict::new(py);
        e.set_item("name", &s.name)?;
        e.set_item("markers", s.markers.clone())?;
        sets.append(e)?;
    }
    d.set_item("marker_sets", sets)?;
    d.set_item("unlabeled_markers", f.unlabeled_markers.clone())?;
    d.set_item("rigid_bodies", list(py, &f.rigid_bodies, rigid_body)?)?;
    let skeletons = PyList::empty(py);
    for s in &f.skeletons {
        let e = PyDict::new(py);
        e.set_item("id", s.id)?;
        e.set_item("rigid_bodies", list(py, &s.rigid_bodies, rigid_body)?)?;
        skeletons.append(e)?;
    }
    d.set_item("skeletons", skeletons)?;
    let assets = PyList::empty(py);
    for a in &f.assets {
        let e = PyDict::new(py);
        e.set_item("id", a.id)?;
        e.set_item("rigid_bodies", list(py, &a.rigid_bodies, rigid_body)?)?;
        e.set_item("markers", list(py, &a.markers, marker)?)?;
        assets.append(e)?;
    }
    d.set_item("assets", assets)?;
    d.set_item("labeled_markers", list(py, &f.labeled_markers, marker)?)?;
    d.set_item("force_plates", list(py, &f.force_plates, analog)?)?;
    d.set_item("devices", list(py, &f.devices, analog)?)?;
    d.set_item("timecode", f.timecode)?;
    d.set_item("timecode_subframe", f.timecode_subframe)?;
    d.set_item("timestamp_s", f.timestamp_s)?;
    d.set_item("camera_mid_exposure", f.camera_mid_exposure)?;
    d.set_item("camera_data_received", f.camera_data_received)?;
    d.set_item("transmit", f.transmit)?;
    d.set_item("precision_s", f.precision_s)?;
    d.set_item("precision_fraction", f.precision_fraction)?;
    d.set_item("params", f.params)?;
    d.set_item("models_changed", f.models_changed())?;
    Ok(())
}

fn sender(s: &SenderInfo, d: &D<'_>) -> PyResult<()> {
    d.set_item("name", &s.name)?;
    let t = |a: [u8; 4]| (a[0], a[1], a[2], a[3]);
    d.set_item("app_version", t(s.app_version))?;
    d.set_item("natnet_version", t(s.natnet_version.to_bytes()))?;
    Ok(())
}

fn rb_description<'py>(py: Python<'py>, b: &RigidBodyDescription) -> PyResult<D<'py>> {
    let d = PyDict::new(py);
    d.set_item("type", "rigid_body")?;
    d.set_item("name", &b.name)?;
    d.set_item("id", b.id)?;
    d.set_item("parent_id", b.parent_id)?;
    d.set_item("offset", b.offset)?;
    d.set_item("rotation_offset", b.rotation_offset)?;
    let markers = PyList::empty(py);
    for m in &b.markers {
        let e = PyDict::new(py);
        e.set_item("offset", m.offset)?;
        e.set_item("active_label", m.active_label)?;
        e.set_item("name", &m.name)?;
        markers.append(e)?;
    }
    d.set_item("markers", markers)?;
    Ok(d)
}

fn description<'py>(py: Python<'py>, x: &DataDescription) -> PyResult<D<'py>> {
    let d = PyDict::new(py);
    match x {
        DataDescription::MarkerSet { name, markers } => {
            d.set_item("type", "marker_set")?;
            d.set_item("name", name)?;
            d.set_item("markers", markers.clone())?;
        }
        DataDescription::RigidBody(b) => return rb_description(py, b),
        DataDescription::Skeleton {
            name,
            id,
            rigid_bodies,
        } => {
            d.set_item("type", "skeleton")?;
            d.set_item("name", name)?;
            d.set_item("id", id)?;
            d.set_item("rigid_bodies", list(py, rigid_bodies, rb_description)?)?;
        }
        DataDescription::ForcePlate(p) => {
            d.set_item("type", "force_plate")?;
            d.set_item("id", p.id)?;
            d.set_item("serial", &p.serial)?;
            d.set_item("width", p.width)?;
            d.set_item("length", p.length)?;
            d.set_item("origin", p.origin)?;
            d.set_item("calibration", p.calibration.clone())?;
            d.set_item("corners", p.corners)?;
            d.set_item("plate_type", p.plate_type)?;
            d.set_item("channel_data_type", p.channel_data_type)?;
            d.set_item("channel_names", p.channel_names.clone())?;
        }
        DataDescription::Device(v) => {
            d.set_item("type", "device")?;
            d.set_item("id", v.id)?;
            d.set_item("name", &v.name)?;
            d.set_item("serial", &v.serial)?;
            d.set_item("device_type", v.device_type)?;
            d.set_item("channel_data_type", v.channel_data_type)?;
            d.set_item("channel_names", v.channel_names.clone())?;
        }
        DataDescription::Camera(c) => {
            d.set_item("type", "camera")?;
            d.set_item("name", &c.name)?;
            d.set_item("position", c.position)?;
            d.set_item("orientation", c.orientation)?;
        }
        DataDescription::Other { kind, bytes } => {
            d.set_item("type", "other")?;
            d.set_item("kind", kind)?;
            d.set_item("bytes", PyBytes::new(py, bytes))?;
        }
    }
    Ok(d)
}

fn message<'py>(py: Python<'py>, m: &Message) -> PyResult<D<'py>> {
    let d = PyDict::new(py);
    let kind = match m {
        Message::Connect(s) => {
            sender(s, &d)?;
            "connect"
        }
        Message::Discovery(s) => {
            sender(s, &d)?;
            "discovery"
        }
        Message::ServerInfo(s) => {
            sender(&s.sender, &d)?;
            match &s.connection {
                Some(c) => {
                    d.set_item("clock_frequency_hz", c.clock_frequency_hz)?;
                    d.set_item("data_port", c.data_port)?;
                    d.set_item("multicast", c.multicast)?;
                    d.set_item(
                        "multicast_group",
                        std::net::Ipv4Addr::from(c.multicast_group).to_string(),
                    )?;
                }
                None => d.set_item("clock_frequency_hz", py.None())?,
            }
            "server_info"
        }
        Message::Request(s) => {
            d.set_item("text", s)?;
            "request"
        }
        Message::MessageString(s) => {
            d.set_item("text", s)?;
            "message_string"
        }
        Message::Response(b) => {
            d.set_item("payload", PyBytes::new(py, b))?;
            "response"
        }
        Message::RequestModelDef => "request_modeldef",
        Message::RequestFrameOfData => "request_frame_of_data",
        Message::Disconnect => "disconnect",
        Message::KeepAlive => "keep_alive",
        Message::UnrecognizedRequest => "unrecognized_request",
        Message::EchoRequest(t) => {
            d.set_item("request", t)?;
            "echo_request"
        }
        Message::EchoResponse { request, server } => {
            d.set_item("request", request)?;
            d.set_item("server", server)?;
            "echo_response"
        }
        Message::ModelDefs(m) => {
            d.set_item("descriptions", list(py, &m.descriptions, description)?)?;
            "model_defs"
        }
        Message::FrameOfData(f) => {
            frame(py, f, &d)?;
            "frame_of_data"
        }
        Message::Unknown { id, payload } => {
            d.set_item("id", id)?;
            d.set_item("payload", PyBytes::new(py, payload))?;
            "unknown"
        }
    };
    d.set_item("kind", kind)?;
    Ok(d)
}

/// Decodes one NatNet packet (header included) sent at NatNet `version` `(major, minor)`.
/// Returns a dict with `"kind"`; a bad packet raises `ValueError` naming the byte offset.
#[pyfunction]
#[pyo3(signature = (packet, version = (3, 0)))]
fn natnet_decode<'py>(
    py: Python<'py>,
    packet: &[u8],
    version: (i64, i64),
) -> PyResult<Bound<'py, PyDict>> {
    let (major, minor) = version;
    let byte = |v: i64, what: &str| {
        u8::try_from(v).map_err(|_| {
            PyValueError::new_err(format!("version {what} = {v} must lie in [0, 255]"))
        })
    };
    let v = Version::new(byte(major, "major")?, byte(minor, "minor")?);
    let m = py
        .detach(|| natnet::decode(packet, v))
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    message(py, &m)
}

/// The segment-end frames from a NatNet server (`[mocap]`, `backend = "natnet"`): connects,
/// resolves `mocap.bodies`, then receives in a Rust thread. A native source of `Runner`: the
/// loop reads it without Python.
#[pyclass(name = "NatNetSource", module = "puj._core", frozen, extends = PyNativeDevice)]
pub struct PyNatNetSource {
    pub(crate) source: Shared<NatNetSource>,
    frames: usize,
}

#[pymethods]
impl PyNatNetSource {
    /// Connects to the server of `config` (a `Config` or a TOML path). Errors name the server
    /// (`TimeoutError` when it does not answer) or the body that it does not have.
    #[new]
    fn new(py: Python<'_>, config: &Bound<'_, PyAny>) -> PyResult<PyClassInitializer<Self>> {
        let c = crate::config::resolve(Some(config), None, None)?;
        let mocap = c.mocap.clone();
        let source = py
            .detach(|| NatNetSource::from_config(&mocap))
            .map_err(io_err)?;
        let frames = source.bodies().len();
        let source = Shared::new(source);
        Ok(
            PyClassInitializer::from(PyNativeDevice::source(source.clone()))
                .add_subclass(Self { frames, source }),
        )
    }

    /// The newest measurement since the previous call (frames `(n+1, 4, 4)` in the arm's base
    /// frame, `valid` per body, `stamp_s` the local monotonic receive time, `device_stamp_s`
    /// the server's timestamp, `seq` its frame number), or None if nothing new arrived.
    /// Raises `TimeoutError` once no frame came for `mocap.stale_after_s`.
    fn read(&self) -> PyResult<Option<PyMeasurement>> {
        let mut m = Measurement::empty(self.frames);
        match self.source.lock().read(&mut m).map_err(io_err)? {
            true => Ok(Some(PyMeasurement::from_inner(m))),
            false => Ok(None),
        }
    }

    /// Waits until the first frame has arrived (without consuming it), at most `timeout_s`
    /// (`TimeoutError` naming the server), so that a run's first tick has a measurement.
    #[pyo3(signature = (timeout_s=2.0))]
    fn wait_for_frame(&self, py: Python<'_>, timeout_s: f64) -> PyResult<()> {
        if !(timeout_s.is_finite() && timeout_s >= 0.0) {
            return Err(PyValueError::new_err(format!(
                "timeout_s = {timeout_s} must be a finite number ≥ 0"
            )));
        }
        let source = self.source.clone();
        py.detach(move || source.lock().wait_for_frame(timeout_s))
            .map_err(io_err)
    }

    /// Releases the connection: the receiving thread stops and its socket is closed
    /// (idempotent). Reads after it find nothing new, until `mocap.stale_after_s` raises.
    fn close(&self, py: Python<'_>) {
        let source = self.source.clone();
        py.detach(move || source.lock().close());
    }

    /// The server and the stream: `backend`, `device`, `server` (application name),
    /// `app_version`, `natnet_version` (4-tuples), `multicast`, `bodies` (the configured ones in
    /// frame order: `name`, `id`), `server_bodies` (every rigid body of the model
    /// definitions), `frames_received`, `bad_packets`, and `latency_s`: the server's latency of
    /// the newest frame read (camera mid-exposure → transmit, from its camera stamps) plus
    /// its time from arrival to now, or None before the first frame.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let src = self.source.lock();
        let client = src.feed();
        let d = PyDict::new(py);
        let si = client.server_info();
        let t = |a: [u8; 4]| (a[0], a[1], a[2], a[3]);
        d.set_item("backend", "natnet")?;
        d.set_item("device", client.name())?;
        d.set_item("server", &si.sender.name)?;
        d.set_item("app_version", t(si.sender.app_version))?;
        d.set_item("natnet_version", t(client.version().to_bytes()))?;
        let defs = client.model_defs();
        let body = |id: i32| -> PyResult<Bound<'py, PyDict>> {
            let b = PyDict::new(py);
            b.set_item(
                "name",
                defs.rigid_bodies()
                    .find(|r| r.id == id)
                    .map(|r| r.name.clone()),
            )?;
            b.set_item("id", id)?;
            Ok(b)
        };
        let bodies = PyList::empty(py);
        for b in src.bodies() {
            bodies.append(body(b.id)?)?;
        }
        d.set_item("bodies", bodies)?;
        let all = PyList::empty(py);
        for r in defs.rigid_bodies() {
            all.append(body(r.id)?)?;
        }
        d.set_item("server_bodies", all)?;
        let conn = si.connection;
        d.set_item("multicast", conn.is_some_and(|c| c.multicast))?;
        let (frames, bad, _) = client.stats();
        d.set_item("frames_received", frames)?;
        d.set_item("bad_packets", bad)?;
        let last = src.last_frame();
        let hz = conn.map_or(0, |c| c.clock_frequency_hz);
        let latency = (last.received_s > 0.0).then(|| {
            let f = &last.frame;
            let server =
                if hz > 0 && f.transmit >= f.camera_mid_exposure && f.camera_mid_exposure > 0 {
                    (f.transmit - f.camera_mid_exposure) as f64 / hz as f64
                } else {
                    0.0
                };
            server + (puj_io::clock::monotonic_s() - last.received_s)
        });
        d.set_item("latency_s", latency)?;
        Ok(d)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(natnet_decode, m)?)?;
    m.add_class::<PyNatNetSource>()?;
    Ok(())
}
