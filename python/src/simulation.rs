//! `viscomelt.Simulation`: one scene stepped frame by frame from Python, with zero-copy numpy
//! views of the particle fields and hooks after every frame and every substep.
//!
//! Views and their lifetime. `sim.positions` and the other field properties are numpy arrays
//! over the simulation's own memory (no copy). The solver may reallocate or reorder that memory
//! while it steps (particles are periodically re-sorted along a space-filling curve), so before
//! it runs with the GIL released every view still alive is *retired*: the simulation carries on
//! with a copy of the field and the old memory is handed to the view's base object
//! ([`FieldBuffer`]), which frees it when the last view is gone. An old view therefore never
//! dangles: after `advance_frame` it holds the values it showed before (and writes to it no
//! longer reach the simulation); read the property again for the new state. A view obtained
//! inside a hook is live for the rest of that hook. The copy is made only for fields whose views
//! are still referenced, so a script that re-reads the properties pays nothing.

use std::any::Any;
use std::sync::{Mutex, MutexGuard};

use numpy::ndarray::ArrayView1;
use numpy::ndarray::ArrayView2;
use numpy::{Element, PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use viscomelt::interrupt::{Interrupt, SIGINT, SignalGuard};
use viscomelt::sim::SimError;

use crate::convert;
use crate::errors::{SimulationError, py_err};
use crate::scene::Scene;

/// Owns the memory of retired views (see the module docs); the base object of every field view.
#[pyclass(module = "viscomelt._core", name = "_FieldBuffer", frozen)]
pub struct FieldBuffer {
    retired: Mutex<Option<Box<dyn Any + Send>>>,
}

/// The particle fields exposed as views.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Field {
    Position,
    Velocity,
    Temperature,
    Id,
    Mass,
    Object,
}

const FIELDS: [Field; 6] = [Field::Position, Field::Velocity, Field::Temperature, Field::Id, Field::Mass, Field::Object];

/// Where the library simulation is.
enum State {
    /// Between frames: Python may read and write it.
    Ready(Box<viscomelt::Simulation>),
    /// Stepping with the GIL released: no access.
    Stepping,
    /// Stepping, paused inside a substep hook: the solver lent out its `&mut Simulation` for the
    /// hook's duration, and it is reached through this pointer until the hook returns.
    InHook(*mut viscomelt::Simulation),
    /// Became unstable: readable, cannot advance.
    Failed(Box<viscomelt::Simulation>, String),
}

// SAFETY: the raw pointer of `InHook` is only dereferenced while the thread that lent it waits in
// the substep callback for the hooks to return, with the GIL held by the hook's thread; it is
// replaced by `Stepping` before the callback returns.
unsafe impl Send for State {}

struct Inner {
    state: State,
    buffers: [Option<Py<FieldBuffer>>; FIELDS.len()],
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A field's memory as (pointer, rows, columns); None for an absent temperature field.
struct RawField {
    pointer: *const u8,
    rows: usize,
}

fn raw_field(sim: &mut viscomelt::Simulation, field: Field) -> Option<RawField> {
    let len = sim.particles().len();
    let pointer = match field {
        Field::Position => sim.particles().position.as_ptr().cast::<u8>(),
        Field::Velocity => sim.particles_mut().velocity.as_mut_ptr().cast::<u8>().cast_const(),
        Field::Temperature => {
            if sim.particles().temperature.is_empty() {
                return None;
            }
            sim.particles_mut().temperature.as_mut_ptr().cast::<u8>().cast_const()
        }
        Field::Id => sim.particles().id.as_ptr().cast::<u8>(),
        Field::Mass => sim.particles().mass.as_ptr().cast::<u8>(),
        Field::Object => sim.particles().object.as_ptr().cast::<u8>(),
    };
    Some(RawField { pointer, rows: len })
}

/// Hands the memory of every field that still has views to those views' buffer, leaving the
/// simulation with a copy (see the module docs).
fn retire(_gil: Python<'_>, buffers: &mut [Option<Py<FieldBuffer>>; FIELDS.len()], sim: &mut viscomelt::Simulation) {
    fn swap_out<T: Clone + Send + 'static>(values: &mut Vec<T>) -> Box<dyn Any + Send> {
        let copy = values.clone();
        Box::new(std::mem::replace(values, copy))
    }
    for (slot, field) in buffers.iter_mut().zip(FIELDS) {
        let Some(buffer) = slot.take() else { continue };
        // SAFETY: reading the reference count of a live object with the GIL held.
        if unsafe { pyo3::ffi::Py_REFCNT(buffer.as_ptr()) } <= 1 {
            continue;
        }
        let particles = sim.particles_mut();
        let old = match field {
            Field::Position => swap_out(&mut particles.position),
            Field::Velocity => swap_out(&mut particles.velocity),
            Field::Temperature => swap_out(&mut particles.temperature),
            Field::Id => swap_out(&mut particles.id),
            Field::Mass => swap_out(&mut particles.mass),
            Field::Object => swap_out(&mut particles.object),
        };
        *lock(&buffer.get().retired) = Some(old);
    }
}

/// A simulation of one scene, advanced frame by frame.
#[pyclass(module = "viscomelt._core", frozen)]
pub struct Simulation {
    inner: Mutex<Inner>,
    scene: Py<Scene>,
    frame_hooks: Mutex<Vec<Py<PyAny>>>,
    substep_hooks: Mutex<Vec<Py<PyAny>>>,
}

impl Simulation {
    /// Runs `work` on the library simulation unless it is stepping.
    fn with_sim<R>(&self, work: impl FnOnce(&mut viscomelt::Simulation) -> R) -> PyResult<R> {
        let mut inner = lock(&self.inner);
        match &mut inner.state {
            State::Ready(sim) | State::Failed(sim, _) => Ok(work(sim)),
            // SAFETY: see `State::InHook`.
            State::InHook(sim) => Ok(work(unsafe { &mut **sim })),
            State::Stepping => Err(stepping_error()),
        }
    }

    /// A numpy view of `field` (see the module docs), writable or not.
    fn view<'py, T: Element, const COLUMNS: usize>(
        slf: &Bound<'py, Self>,
        field: Field,
        writable: bool,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        let py = slf.py();
        let fresh = Py::new(py, FieldBuffer { retired: Mutex::new(None) })?;
        let (raw, buffer) = {
            let mut inner = lock(&slf.get().inner);
            let raw = match &mut inner.state {
                State::Ready(sim) | State::Failed(sim, _) => raw_field(sim, field),
                // SAFETY: see `State::InHook`.
                State::InHook(sim) => raw_field(unsafe { &mut **sim }, field),
                State::Stepping => return Err(stepping_error()),
            };
            let Some(raw) = raw else { return Ok(None) };
            let slot = &mut inner.buffers[field as usize];
            let buffer = slot.get_or_insert(fresh).clone_ref(py);
            (raw, buffer)
        };
        let container = buffer.into_bound(py).into_any();
        // SAFETY: the memory belongs either to the simulation's current field, which is not
        // reallocated before `retire` hands it to `container`, or (after retirement) to
        // `container` itself; the array keeps `container` alive.
        let array = unsafe {
            if COLUMNS == 1 {
                let view = ArrayView1::from_shape_ptr(raw.rows, raw.pointer.cast::<T>());
                PyArray1::borrow_from_array(&view, container).into_any()
            } else {
                let view = ArrayView2::from_shape_ptr((raw.rows, COLUMNS), raw.pointer.cast::<T>());
                PyArray2::borrow_from_array(&view, container).into_any()
            }
        };
        if !writable {
            array.getattr("flags")?.setattr("writeable", false)?;
        }
        Ok(Some(array))
    }

    fn callable(hook: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        if !hook.is_callable() {
            return Err(PyTypeError::new_err(format!("a hook must be callable, got {}", hook.get_type().name()?)));
        }
        Ok(hook.clone().unbind())
    }
}

/// A SIGINT handler that raises `interrupt` and chains to Python's own, while Python handles SIGINT itself
/// (its default raises KeyboardInterrupt); none where SIGINT is ignored or left to the default action.
pub(crate) fn sigint_guard(py: Python<'_>, interrupt: &Interrupt) -> PyResult<Option<SignalGuard>> {
    let signal = py.import("signal")?;
    let current = signal.call_method1("getsignal", (signal.getattr("SIGINT")?,))?;
    if current.is_none() || current.eq(signal.getattr("SIG_DFL")?)? || current.eq(signal.getattr("SIG_IGN")?)? {
        return Ok(None);
    }
    Ok(Some(SignalGuard::install(interrupt, &[SIGINT])?))
}

fn stepping_error() -> PyErr {
    SimulationError::new_err("the simulation is advancing in another thread; read it from a hook or after advance_frame returns")
}

/// Calls the substep hooks with the simulation lent to them, then retires the views they kept.
fn call_substep_hooks(
    py: Python<'_>,
    owner: &Py<Simulation>,
    hooks: &[Py<PyAny>],
    sim: &mut viscomelt::Simulation,
) -> PyResult<()> {
    let this = owner.get();
    lock(&this.inner).state = State::InHook(std::ptr::from_mut(sim));
    let result = hooks.iter().try_for_each(|hook| hook.call1(py, (owner.clone_ref(py),)).map(drop));
    let mut inner = lock(&this.inner);
    retire(py, &mut inner.buffers, sim);
    inner.state = State::Stepping;
    result
}

/// Adds "raised in a ... hook at frame f, t = ..." to an exception from a hook.
fn annotate(py: Python<'_>, error: &PyErr, note: String) {
    // A note is a courtesy: an exception object that refuses one is raised as it is.
    let _ = error.value(py).call_method1("add_note", (note,));
}

#[pymethods]
impl Simulation {
    /// Sets up `scene` (samples every object and collider); `meshes` gives some objects'
    /// meshes as arrays, as in `viscomelt.run`.
    #[new]
    #[pyo3(signature = (scene, meshes=None))]
    fn new(py: Python<'_>, scene: Bound<'_, Scene>, meshes: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let meshes = convert::meshes_from_py(meshes, &scene.get().inner)?;
        let library_scene = scene.get().inner.clone();
        let sim = py.detach(move || viscomelt::Simulation::with_meshes(&library_scene, meshes)).map_err(py_err)?;
        Ok(Self {
            inner: Mutex::new(Inner { state: State::Ready(Box::new(sim)), buffers: Default::default() }),
            scene: scene.unbind(),
            frame_hooks: Mutex::new(Vec::new()),
            substep_hooks: Mutex::new(Vec::new()),
        })
    }

    /// Simulates up to the next frame (landing on its time exactly) and returns its statistics.
    /// The GIL is released while stepping; `substep_hook` and the hooks added with
    /// `add_substep_hook` run after every step, those of `add_frame_hook` after the frame. An
    /// exception raised in a hook is raised from here (with a note saying where); after one in a
    /// substep hook the frame is unfinished and the next call finishes it.
    #[pyo3(signature = (substep_hook=None))]
    fn advance_frame<'py>(slf: &Bound<'py, Self>, substep_hook: Option<Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyDict>> {
        let py = slf.py();
        let this = slf.get();
        let mut hooks: Vec<Py<PyAny>> = lock(&this.substep_hooks).iter().map(|h| h.clone_ref(py)).collect();
        if let Some(hook) = &substep_hook {
            hooks.push(Self::callable(hook)?);
        }
        let mut sim = {
            let mut inner = lock(&this.inner);
            let sim = match std::mem::replace(&mut inner.state, State::Stepping) {
                State::Ready(sim) => sim,
                State::Failed(sim, message) => {
                    inner.state = State::Failed(sim, message.clone());
                    return Err(SimulationError::new_err(format!("the simulation failed earlier and cannot go on: {message}")));
                }
                other => {
                    inner.state = other;
                    return Err(SimulationError::new_err("advance_frame cannot be called from a hook or while another thread advances"));
                }
            };
            if sim.finished() {
                let frames = sim.settings().frames;
                inner.state = State::Ready(sim);
                return Err(SimulationError::new_err(format!("all {frames} frames of the scene are simulated")));
            }
            let mut sim = sim;
            retire(py, &mut inner.buffers, &mut sim);
            sim
        };
        let owner = slf.clone().unbind();
        let mut raised: Option<PyErr> = None;
        let mut interrupted: Option<PyErr> = None;
        let (raised_slot, interrupted_slot) = (&mut raised, &mut interrupted);
        let interrupt = Interrupt::new();
        let signals = sigint_guard(py, &interrupt)?;
        let (sim, result) = py.detach(move || {
            let result = sim
                .advance_frame_with(&mut |lent: &mut viscomelt::Simulation| {
                    let frame = lent.clock().frame + 1;
                    // The GIL is taken only when a signal came: Python's handler decides what it means.
                    if interrupt.pending().is_some() {
                        interrupt.clear();
                        if let Err(error) = Python::attach(|py| py.check_signals()) {
                            *interrupted_slot = Some(error);
                            return Err(SimError::Interrupted { frame });
                        }
                    }
                    if hooks.is_empty() {
                        return Ok(());
                    }
                    Python::attach(|py| call_substep_hooks(py, &owner, &hooks, lent)).map_err(|error| {
                        *raised_slot = Some(error);
                        SimError::Interrupted { frame }
                    })
                })
                .cloned();
            (sim, result)
        });
        drop(signals);
        let (frame, time) = (sim.clock().frame, sim.clock().time);
        {
            let mut inner = lock(&this.inner);
            inner.state = match &result {
                Err(error @ SimError::Unstable { .. }) if raised.is_none() => State::Failed(sim, error.to_string()),
                _ => State::Ready(sim),
            };
        }
        if let Some(error) = interrupted {
            annotate(py, &error, format!("raised by a signal during frame {} of viscomelt.Simulation (t = {time:.6} s); the next advance_frame finishes that frame", frame + 1));
            return Err(error);
        }
        if let Some(error) = raised {
            annotate(py, &error, format!("raised in a substep hook of viscomelt.Simulation during frame {} (t = {time:.6} s); the next advance_frame finishes that frame", frame + 1));
            return Err(error);
        }
        let stats = result.map_err(py_err)?;
        let stats = convert::stats_to_py(py, &stats)?;
        let frame_hooks: Vec<Py<PyAny>> = lock(&this.frame_hooks).iter().map(|h| h.clone_ref(py)).collect();
        for hook in frame_hooks {
            if let Err(error) = hook.call1(py, (slf.clone(),)) {
                annotate(py, &error, format!("raised in a frame hook of viscomelt.Simulation after frame {frame}; the frame itself is complete"));
                return Err(error);
            }
        }
        Ok(stats)
    }

    /// Calls `hook(sim)` after every frame.
    fn add_frame_hook(&self, hook: &Bound<'_, PyAny>) -> PyResult<()> {
        lock(&self.frame_hooks).push(Self::callable(hook)?);
        Ok(())
    }

    /// Calls `hook(sim)` after every substep (GIL re-acquired for it).
    fn add_substep_hook(&self, hook: &Bound<'_, PyAny>) -> PyResult<()> {
        lock(&self.substep_hooks).push(Self::callable(hook)?);
        Ok(())
    }

    /// Removes every frame and substep hook.
    fn clear_hooks(&self) {
        lock(&self.frame_hooks).clear();
        lock(&self.substep_hooks).clear();
    }

    /// Positions (N, 3) float32, m; read-only view.
    #[getter]
    fn positions<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        Ok(Self::view::<f32, 3>(slf, Field::Position, false)?.expect("positions always exist"))
    }

    /// Velocities (N, 3) float32, m/s; writable view.
    #[getter]
    fn velocities<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        Ok(Self::view::<f32, 3>(slf, Field::Velocity, true)?.expect("velocities always exist"))
    }

    /// Temperatures (N,) float64, °C; writable view; None when the scene has no temperature
    /// field (no `[thermal]`, no heated collider and no temperature on any object).
    #[getter]
    fn temperatures<'py>(slf: &Bound<'py, Self>) -> PyResult<Option<Bound<'py, PyAny>>> {
        Self::view::<f64, 1>(slf, Field::Temperature, true)
    }

    /// Stable particle ids (N,) int64 (the USD `ids`); read-only view.
    #[getter]
    fn ids<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        Ok(Self::view::<i64, 1>(slf, Field::Id, false)?.expect("ids always exist"))
    }

    /// Masses (N,) float32, kg; read-only view.
    #[getter]
    fn masses<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        Ok(Self::view::<f32, 1>(slf, Field::Mass, false)?.expect("masses always exist"))
    }

    /// Index into `object_names` of each particle's object (N,) uint16; read-only view.
    #[getter]
    fn objects<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        Ok(Self::view::<u16, 1>(slf, Field::Object, false)?.expect("objects always exist"))
    }

    /// Melt fraction of each particle (N,) float32 in [0, 1] (a new array, not a view).
    fn melt_fraction<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let values = self.with_sim(|sim| sim.melt_fraction())?;
        Ok(PyArray1::from_vec(py, values))
    }

    /// Boundary (collider) particle positions (M, 3) float32, m (a new array).
    fn boundary_positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let flat = self.with_sim(|sim| sim.boundary().position.iter().flat_map(|p| p.to_array()).collect::<Vec<f32>>())?;
        let rows = flat.len() / 3;
        PyArray1::from_vec(py, flat).reshape([rows, 3])
    }

    /// The last finished frame (1 at the start).
    #[getter]
    fn frame(&self) -> PyResult<u32> {
        self.with_sim(|sim| sim.clock().frame)
    }

    /// Simulated time, s.
    #[getter]
    fn time(&self) -> PyResult<f64> {
        self.with_sim(|sim| sim.clock().time)
    }

    /// Solver steps since the start.
    #[getter]
    fn steps(&self) -> PyResult<u64> {
        self.with_sim(|sim| sim.clock().steps)
    }

    /// Frames in the scene.
    #[getter]
    fn frames(&self) -> PyResult<u32> {
        self.with_sim(|sim| sim.settings().frames)
    }

    /// Whether every frame of the scene has been simulated.
    #[getter]
    fn finished(&self) -> PyResult<bool> {
        self.with_sim(|sim| sim.finished())
    }

    /// Simulated particles.
    #[getter]
    fn particle_count(&self) -> PyResult<usize> {
        self.with_sim(|sim| sim.particles().len())
    }

    /// Lattice spacing (also the particles' diameter in the caches), m.
    #[getter]
    fn particle_spacing(&self) -> PyResult<f32> {
        self.with_sim(|sim| sim.settings().particle_spacing)
    }

    /// The temperature of every particle when the scene has no temperature field, °C.
    #[getter]
    fn uniform_temperature(&self) -> PyResult<f64> {
        self.with_sim(|sim| sim.settings().uniform_temperature)
    }

    /// Frames per second.
    #[getter]
    fn fps(&self) -> PyResult<f64> {
        self.with_sim(|sim| sim.settings().fps)
    }

    /// Object names, indexed by `objects`.
    #[getter]
    fn object_names(&self) -> PyResult<Vec<String>> {
        self.with_sim(|sim| sim.object_names().to_vec())
    }

    /// Statistics of the last finished frame.
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let stats = self.with_sim(|sim| sim.frame_stats().clone())?;
        convert::stats_to_py(py, &stats)
    }

    /// The scene being simulated.
    #[getter]
    fn scene(&self, py: Python<'_>) -> Py<Scene> {
        self.scene.clone_ref(py)
    }

    /// Why the simulation failed (it became unstable), or None.
    #[getter]
    fn failure(&self) -> Option<String> {
        match &lock(&self.inner).state {
            State::Failed(_, message) => Some(message.clone()),
            _ => None,
        }
    }

    fn __repr__(&self) -> PyResult<String> {
        self.with_sim(|sim| {
            format!("Simulation(particles={}, frame={}/{}, time={:.4} s)", sim.particles().len(), sim.clock().frame, sim.settings().frames, sim.clock().time)
        })
    }
}
