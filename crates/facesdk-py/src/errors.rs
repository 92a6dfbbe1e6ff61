//! The one bridge between the crates' error enums and `facesdk.errors`.
//!
//! Every native error becomes the public class of its domain, raised here and nowhere
//! else: a rig error is an `AdaptationError`, a reconstruction kernel's a
//! `ReconstructionError`, the GLB writer's an `ExportError`, the rasterizer's a
//! `RenderError`, and the texture kernels' a `TextureError`. A panic never crosses into
//! Python as `PanicException`: [`guarded`] turns it into `InternalError`, which says it
//! is a bug. While a guarded call runs, the panic's own report on stderr is held back
//! (the error carries its message) unless `FACESDK_DEBUG` is set: a command-line user
//! sees one line.

use std::fmt::Display;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Once;

use pyo3::import_exception;
use pyo3::prelude::*;

import_exception!(facesdk.errors, AdaptationError);
import_exception!(facesdk.errors, ExportError);
import_exception!(facesdk.errors, InternalError);
import_exception!(facesdk.errors, ReconstructionError);
import_exception!(facesdk.errors, RenderError);
import_exception!(facesdk.errors, TextureError);

/// Which stage of facesdk a native call belongs to; it picks the exception class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Domain {
    Reconstruction,
    Adaptation,
    Texture,
    Render,
    Export,
}

/// A failed native call: its domain and its message.
#[derive(Debug)]
pub(crate) struct Failure {
    domain: Domain,
    message: String,
}

impl Failure {
    pub(crate) fn new(domain: Domain, message: impl Display) -> Self {
        Self {
            domain,
            message: message.to_string(),
        }
    }
}

impl From<facesdk_rig::RigError> for Failure {
    fn from(e: facesdk_rig::RigError) -> Self {
        Self::new(Domain::Adaptation, e)
    }
}

impl From<facesdk_recon::ReconError> for Failure {
    fn from(e: facesdk_recon::ReconError) -> Self {
        Self::new(Domain::Reconstruction, e)
    }
}

impl From<facesdk_gltf::ExportError> for Failure {
    fn from(e: facesdk_gltf::ExportError) -> Self {
        Self::new(Domain::Export, e)
    }
}

impl From<facesdk_render::RenderError> for Failure {
    fn from(e: facesdk_render::RenderError) -> Self {
        Self::new(Domain::Render, e)
    }
}

impl From<Failure> for PyErr {
    fn from(f: Failure) -> Self {
        let m = f.message;
        match f.domain {
            Domain::Reconstruction => ReconstructionError::new_err(m),
            Domain::Adaptation => AdaptationError::new_err(m),
            Domain::Texture => TextureError::new_err(m),
            Domain::Render => RenderError::new_err(m),
            Domain::Export => ExportError::new_err(m),
        }
    }
}

/// `?` for the crates' results inside a binding: `.raise()?` raises the error's own
/// domain, `.raise_as(d)?` a caller's (the texture step runs the rasterizer's kernels).
pub(crate) trait Raise<T> {
    fn raise(self) -> PyResult<T>;
    fn raise_as(self, domain: Domain) -> PyResult<T>;
}

impl<T, E> Raise<T> for Result<T, E>
where
    E: Display,
    Failure: From<E>,
{
    fn raise(self) -> PyResult<T> {
        self.map_err(|e| Failure::from(e).into())
    }

    fn raise_as(self, domain: Domain) -> PyResult<T> {
        self.map_err(|e| Failure::new(domain, e).into())
    }
}

/// Runs the body of a binding; a panic in it (a bug) comes out as `InternalError`
/// naming the routine, never as a `PanicException` traceback.
pub(crate) fn guarded<T>(routine: &str, body: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    guarded_with(routine, body, InternalError::new_err)
}

/// Guarded calls running now (on any thread; their rayon workers panic elsewhere).
static GUARDED: AtomicUsize = AtomicUsize::new(0);
static QUIET_HOOK: Once = Once::new();

struct Running;

impl Running {
    fn start() -> Self {
        GUARDED.fetch_add(1, Ordering::SeqCst);
        Self
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        GUARDED.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Installs, once, a panic hook that stays silent while a guarded call runs (the
/// panic becomes an `InternalError` with its message) and otherwise, or with
/// `FACESDK_DEBUG` set, reports as the previous hook did.
pub(crate) fn quiet_panics() {
    QUIET_HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let debug = std::env::var_os("FACESDK_DEBUG").is_some_and(|v| !v.is_empty());
            if debug || GUARDED.load(Ordering::SeqCst) == 0 {
                previous(info);
            }
        }));
    });
}

/// Runs native work that a binding handed to the thread pool (it returns before the
/// work ends): a panic in it comes back as the message of the `InternalError` that
/// [`Bug::raise`] makes, held back from stderr as in [`guarded`].
pub(crate) fn caught<T>(routine: &str, body: impl FnOnce() -> T) -> Result<T, Bug> {
    let _running = Running::start();
    catch_unwind(AssertUnwindSafe(body)).map_err(|payload| Bug(bug_message(routine, &*payload)))
}

/// A panic caught by [`caught`]: its message.
#[derive(Debug)]
pub(crate) struct Bug(String);

impl Bug {
    pub(crate) fn raise<T>(self) -> PyResult<T> {
        Err(InternalError::new_err(self.0))
    }
}

fn bug_message(routine: &str, payload: &(dyn std::any::Any + Send)) -> String {
    let what = payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "no message".into());
    format!(
        "facesdk bug: the native routine {routine} failed ({what}); please report it with \
         the input that caused it"
    )
}

fn guarded_with<T>(
    routine: &str,
    body: impl FnOnce() -> PyResult<T>,
    bug: impl FnOnce(String) -> PyErr,
) -> PyResult<T> {
    let _running = Running::start();
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(result) => result,
        Err(payload) => Err(bug(bug_message(routine, &*payload))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tests count guarded calls: one at a time.
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

    #[test]
    fn a_panic_becomes_an_error_naming_the_routine() {
        let _one = SERIAL
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        Python::initialize();
        Python::attach(|py| {
            let err = guarded_with(
                "kernel",
                || -> PyResult<()> { panic!("boom") },
                pyo3::exceptions::PyRuntimeError::new_err,
            )
            .unwrap_err();
            let text = err.value(py).to_string();
            assert!(text.contains("kernel") && text.contains("boom") && text.contains("bug"));
            assert_eq!(
                guarded_with("kernel", || Ok(3), |_| unreachable!()).unwrap(),
                3
            );
        });
    }

    #[test]
    fn a_panic_in_pool_work_comes_back_as_a_bug_naming_the_routine() {
        let _one = SERIAL
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let outcome = std::thread::spawn(|| caught("job", || -> u32 { panic!("boom") }))
            .join()
            .expect("the panic stays inside caught");
        let Bug(text) = outcome.unwrap_err();
        assert!(text.contains("job") && text.contains("boom") && text.contains("bug"));
        assert_eq!(caught("job", || 3).unwrap(), 3);
        assert_eq!(GUARDED.load(Ordering::SeqCst), 0);
    }

    #[test]
    fn guarded_calls_are_counted_while_they_run_even_when_they_panic() {
        let _one = SERIAL
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        Python::initialize();
        quiet_panics();
        quiet_panics(); // installs once
        let before = GUARDED.load(Ordering::SeqCst);
        let inside = guarded_with(
            "count",
            || Ok(GUARDED.load(Ordering::SeqCst)),
            pyo3::exceptions::PyRuntimeError::new_err,
        )
        .unwrap();
        assert!(inside > before);
        let _ = guarded_with(
            "count",
            || -> PyResult<()> { panic!("quiet") },
            pyo3::exceptions::PyRuntimeError::new_err,
        );
        assert_eq!(GUARDED.load(Ordering::SeqCst), before);
    }
}
