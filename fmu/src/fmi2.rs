//! The FMI 2.0 co-simulation C API (`fmi2Functions.h`) over [`crate::instance::Instance`].
//!
//! Written by hand: the types are the handful of C typedefs of `fmi2TypesPlatform.h` and
//! `fmi2FunctionTypes.h` (the FMI crates on crates.io import FMUs, or export FMI 3.0 from a
//! derive macro over a fixed struct, while this FMU's variables follow the configuration).
//! Every entry point checks its pointers, runs under `catch_unwind` (a panic becomes a logged
//! fmi2Fatal, never an unwind into the importer) and reports each error through the
//! importer's logger with the instance name before returning fmi2Error.
#![allow(
    non_snake_case,
    non_camel_case_types,
    non_upper_case_globals,
    clippy::missing_safety_doc
)]

use crate::instance::{FmuError, Instance, Snapshot};
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

pub type fmi2Component = *mut c_void;
pub type fmi2ComponentEnvironment = *mut c_void;
pub type fmi2FMUstate = *mut c_void;
pub type fmi2ValueReference = u32;
pub type fmi2Real = f64;
pub type fmi2Integer = c_int;
pub type fmi2Boolean = c_int;
pub type fmi2Char = c_char;
pub type fmi2String = *const fmi2Char;
pub type fmi2Byte = c_char;
pub type fmi2Status = c_int;

pub const fmi2OK: fmi2Status = 0;
pub const fmi2Warning: fmi2Status = 1;
pub const fmi2Discard: fmi2Status = 2;
pub const fmi2Error: fmi2Status = 3;
pub const fmi2Fatal: fmi2Status = 4;
pub const fmi2Pending: fmi2Status = 5;

pub const fmi2ModelExchange: c_int = 0;
pub const fmi2CoSimulation: c_int = 1;

/// fmi2StatusKind
pub const fmi2DoStepStatus: c_int = 0;
pub const fmi2PendingStatus: c_int = 1;
pub const fmi2LastSuccessfulTime: c_int = 2;
pub const fmi2Terminated: c_int = 3;

pub type fmi2CallbackLogger = Option<
    unsafe extern "C" fn(
        fmi2ComponentEnvironment,
        fmi2String,
        fmi2Status,
        fmi2String,
        fmi2String,
        ...
    ),
>;
pub type fmi2CallbackAllocateMemory = Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>;
pub type fmi2CallbackFreeMemory = Option<unsafe extern "C" fn(*mut c_void)>;
pub type fmi2StepFinished = Option<unsafe extern "C" fn(fmi2ComponentEnvironment, fmi2Status)>;

#[repr(C)]
pub struct fmi2CallbackFunctions {
    pub logger: fmi2CallbackLogger,
    pub allocateMemory: fmi2CallbackAllocateMemory,
    pub freeMemory: fmi2CallbackFreeMemory,
    pub stepFinished: fmi2StepFinished,
    pub componentEnvironment: fmi2ComponentEnvironment,
}

/// What the C side holds: the instance and the importer's logger.
pub struct Component {
    name: CString,
    logger: fmi2CallbackLogger,
    env: fmi2ComponentEnvironment,
    logging_on: bool,
    pub inst: Instance,
}

impl Component {
    fn log(&self, status: fmi2Status, category: &str, msg: &str) {
        if status == fmi2OK && !self.logging_on {
            return;
        }
        log_to(self.logger, self.env, &self.name, status, category, msg);
    }
    fn fail(&self, e: &FmuError) -> fmi2Status {
        let mut msg = e.to_string();
        let mut src = std::error::Error::source(e);
        while let Some(s) = src {
            let t = s.to_string();
            if !msg.contains(&t) {
                msg.push_str(": ");
                msg.push_str(&t);
            }
            src = s.source();
        }
        self.log(fmi2Error, "logStatusError", &msg);
        fmi2Error
    }
}

fn log_to(
    logger: fmi2CallbackLogger,
    env: fmi2ComponentEnvironment,
    name: &CStr,
    status: fmi2Status,
    category: &str,
    msg: &str,
) {
    let Some(f) = logger else { return };
    let cat = CString::new(category).unwrap_or_default();
    let m = CString::new(msg.replace('\0', " ")).unwrap_or_default();
    // the message goes through "%s" so that a '%' in it is not read as a format directive
    unsafe {
        f(
            env,
            name.as_ptr(),
            status,
            cat.as_ptr(),
            c"%s".as_ptr(),
            m.as_ptr(),
        )
    };
}

/// Run `f` on the component behind `c`, with the panic guard.
fn with<F>(c: fmi2Component, call: &str, f: F) -> fmi2Status
where
    F: FnOnce(&mut Component) -> fmi2Status,
{
    if c.is_null() {
        return fmi2Error;
    }
    // SAFETY: a non-null component is one fmi2Instantiate returned (the FMI contract)
    let comp = unsafe { &mut *(c as *mut Component) };
    match catch_unwind(AssertUnwindSafe(|| f(comp))) {
        Ok(s) => s,
        Err(p) => {
            let what = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            // SAFETY: as above; the closure that panicked no longer borrows the component
            let comp = unsafe { &*(c as *const Component) };
            log_to(
                comp.logger,
                comp.env,
                &comp.name,
                fmi2Fatal,
                "logStatusFatal",
                &format!("{call}: internal error (panic): {what}"),
            );
            fmi2Fatal
        }
    }
}

fn status_of(comp: &Component, r: Result<(), FmuError>) -> fmi2Status {
    match r {
        Ok(()) => fmi2OK,
        Err(e) => comp.fail(&e),
    }
}

/// A slice from a C array, or an error when it is null with a non-zero length.
unsafe fn slice<'a, T>(ptr: *const T, n: usize) -> Option<&'a [T]> {
    if n == 0 {
        Some(&[])
    } else if ptr.is_null() {
        None
    } else {
        Some(std::slice::from_raw_parts(ptr, n))
    }
}

unsafe fn slice_mut<'a, T>(ptr: *mut T, n: usize) -> Option<&'a mut [T]> {
    if n == 0 {
        Some(&mut [])
    } else if ptr.is_null() {
        None
    } else {
        Some(std::slice::from_raw_parts_mut(ptr, n))
    }
}

fn null_arg(comp: &Component, call: &str, what: &str) -> fmi2Status {
    comp.log(
        fmi2Error,
        "logStatusError",
        &format!("{call}: `{what}` is a null pointer"),
    );
    fmi2Error
}

static TYPES_PLATFORM: &CStr = c"default";
static VERSION: &CStr = c"2.0";

#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    TYPES_PLATFORM.as_ptr()
}

#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    VERSION.as_ptr()
}

unsafe fn str_arg(s: fmi2String) -> Option<String> {
    if s.is_null() {
        None
    } else {
        Some(CStr::from_ptr(s).to_string_lossy().into_owned())
    }
}

/// A `file:` URI (`file:///dir`, `file://localhost/dir`, `file:/dir`) as a path.
pub fn path_of_file_uri(uri: &str) -> Option<std::path::PathBuf> {
    let rest = uri.strip_prefix("file:")?;
    let rest = if let Some(r) = rest.strip_prefix("//") {
        // authority: empty or localhost
        let slash = r.find('/')?;
        let host = &r[..slash];
        if !(host.is_empty() || host.eq_ignore_ascii_case("localhost")) {
            return None;
        }
        &r[slash..]
    } else {
        rest
    };
    // percent-decoding
    let b = rest.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            let h = std::str::from_utf8(&b[i + 1..i + 3]).ok()?;
            out.push(u8::from_str_radix(h, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    use std::os::unix::ffi::OsStringExt;
    Some(std::path::PathBuf::from(std::ffi::OsString::from_vec(out)))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instanceName: fmi2String,
    fmuType: c_int,
    fmuGUID: fmi2String,
    fmuResourceLocation: fmi2String,
    functions: *const fmi2CallbackFunctions,
    _visible: fmi2Boolean,
    loggingOn: fmi2Boolean,
) -> fmi2Component {
    let r = catch_unwind(AssertUnwindSafe(|| {
        let (logger, env) = if functions.is_null() {
            (None, std::ptr::null_mut())
        } else {
            ((*functions).logger, (*functions).componentEnvironment)
        };
        let name_s = str_arg(instanceName).unwrap_or_else(|| "evdp".into());
        let name = CString::new(name_s).unwrap_or_default();
        let err = |msg: String| {
            log_to(logger, env, &name, fmi2Error, "logStatusError", &msg);
            std::ptr::null_mut()
        };
        if instanceName.is_null() {
            return err("fmi2Instantiate: `instanceName` is a null pointer".into());
        }
        if functions.is_null() {
            return std::ptr::null_mut();
        }
        if fmuType != fmi2CoSimulation {
            return err(format!(
                "fmi2Instantiate: fmuType {fmuType}: this FMU is co-simulation only (fmi2CoSimulation = 1)"
            ));
        }
        let Some(res) = str_arg(fmuResourceLocation) else {
            return err("fmi2Instantiate: `fmuResourceLocation` is a null pointer (the FMU reads its configuration from resources/)".into());
        };
        let Some(dir) = path_of_file_uri(&res) else {
            return err(format!(
                "fmi2Instantiate: fmuResourceLocation `{res}` is not a local file: URI"
            ));
        };
        let file = dir.join(crate::CONFIG_RESOURCE);
        let text = match std::fs::read_to_string(&file) {
            Ok(t) => t,
            Err(e) => {
                return err(format!(
                    "fmi2Instantiate: cannot read the configuration {}: {e}",
                    file.display()
                ))
            }
        };
        let guid = crate::guid_of(&text);
        match str_arg(fmuGUID) {
            Some(g) if g == guid => {}
            Some(g) => {
                return err(format!(
                "fmi2Instantiate: fmuGUID {g} does not match this FMU's resources ({guid}): the model description and resources come from different exports"
            ))
            }
            None => return err("fmi2Instantiate: `fmuGUID` is a null pointer".into()),
        }
        let origin = format!("{} (in the FMU)", crate::CONFIG_RESOURCE);
        match Instance::new(&text, &origin) {
            Ok(inst) => Box::into_raw(Box::new(Component {
                name,
                logger,
                env,
                logging_on: loggingOn != 0,
                inst,
            })) as fmi2Component,
            Err(e) => err(format!("fmi2Instantiate: {e}")),
        }
    }));
    r.unwrap_or(std::ptr::null_mut())
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: fmi2Component) {
    if c.is_null() {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| {
        drop(Box::from_raw(c as *mut Component));
    }));
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: fmi2Component,
    loggingOn: fmi2Boolean,
    _nCategories: usize,
    _categories: *const fmi2String,
) -> fmi2Status {
    with(c, "fmi2SetDebugLogging", |comp| {
        comp.logging_on = loggingOn != 0;
        fmi2OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: fmi2Component,
    _toleranceDefined: fmi2Boolean,
    _tolerance: fmi2Real,
    startTime: fmi2Real,
    _stopTimeDefined: fmi2Boolean,
    _stopTime: fmi2Real,
) -> fmi2Status {
    with(c, "fmi2SetupExperiment", |comp| {
        let r = comp.inst.setup_experiment(startTime);
        status_of(comp, r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status {
    with(c, "fmi2EnterInitializationMode", |comp| {
        let r = comp.inst.enter_initialization_mode();
        status_of(comp, r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status {
    with(c, "fmi2ExitInitializationMode", |comp| {
        let r = comp.inst.exit_initialization_mode();
        status_of(comp, r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: fmi2Component) -> fmi2Status {
    with(c, "fmi2Terminate", |comp| {
        let r = comp.inst.terminate();
        status_of(comp, r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: fmi2Component) -> fmi2Status {
    with(c, "fmi2Reset", |comp| {
        comp.inst.reset();
        fmi2OK
    })
}

macro_rules! getter {
    ($fname:ident, $ty:ty, $get:ident, |$v:ident| $conv:expr) => {
        #[no_mangle]
        pub unsafe extern "C" fn $fname(
            c: fmi2Component,
            vr: *const fmi2ValueReference,
            nvr: usize,
            value: *mut $ty,
        ) -> fmi2Status {
            with(c, stringify!($fname), |comp| {
                let Some(vrs) = slice(vr, nvr) else {
                    return null_arg(comp, stringify!($fname), "vr");
                };
                let Some(vals) = slice_mut(value, nvr) else {
                    return null_arg(comp, stringify!($fname), "value");
                };
                for (k, &r) in vrs.iter().enumerate() {
                    match comp.inst.$get(r) {
                        Ok($v) => vals[k] = $conv,
                        Err(e) => return comp.fail(&e),
                    }
                }
                fmi2OK
            })
        }
    };
}

macro_rules! setter {
    ($fname:ident, $ty:ty, $set:ident, |$v:ident| $conv:expr) => {
        #[no_mangle]
        pub unsafe extern "C" fn $fname(
            c: fmi2Component,
            vr: *const fmi2ValueReference,
            nvr: usize,
            value: *const $ty,
        ) -> fmi2Status {
            with(c, stringify!($fname), |comp| {
                let Some(vrs) = slice(vr, nvr) else {
                    return null_arg(comp, stringify!($fname), "vr");
                };
                let Some(vals) = slice(value, nvr) else {
                    return null_arg(comp, stringify!($fname), "value");
                };
                for (&r, &$v) in vrs.iter().zip(vals) {
                    if let Err(e) = comp.inst.$set(r, $conv) {
                        return comp.fail(&e);
                    }
                }
                fmi2OK
            })
        }
    };
}

getter!(fmi2GetReal, fmi2Real, get_real, |v| v);
getter!(fmi2GetInteger, fmi2Integer, get_integer, |v| v);
getter!(fmi2GetBoolean, fmi2Boolean, get_boolean, |v| v
    as fmi2Boolean);
setter!(fmi2SetReal, fmi2Real, set_real, |v| v);
setter!(fmi2SetInteger, fmi2Integer, set_integer, |v| v);
setter!(fmi2SetBoolean, fmi2Boolean, set_boolean, |v| v != 0);

#[no_mangle]
pub unsafe extern "C" fn fmi2GetString(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    nvr: usize,
    _value: *mut fmi2String,
) -> fmi2Status {
    with(c, "fmi2GetString", |comp| {
        if nvr == 0 {
            return fmi2OK;
        }
        comp.log(
            fmi2Error,
            "logStatusError",
            "fmi2GetString: this FMU has no String variables",
        );
        fmi2Error
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetString(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    nvr: usize,
    _value: *const fmi2String,
) -> fmi2Status {
    with(c, "fmi2SetString", |comp| {
        if nvr == 0 {
            return fmi2OK;
        }
        comp.log(
            fmi2Error,
            "logStatusError",
            "fmi2SetString: this FMU has no String variables",
        );
        fmi2Error
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: fmi2Component, state: *mut fmi2FMUstate) -> fmi2Status {
    with(c, "fmi2GetFMUstate", |comp| {
        if state.is_null() {
            return null_arg(comp, "fmi2GetFMUstate", "FMUstate");
        }
        match comp.inst.get_state() {
            Ok(s) => {
                // reuse the importer's earlier state object when it passes one back
                let old = *state;
                if !old.is_null() {
                    *(old as *mut Snapshot) = s;
                } else {
                    *state = Box::into_raw(Box::new(s)) as fmi2FMUstate;
                }
                fmi2OK
            }
            Err(e) => comp.fail(&e),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: fmi2Component, state: fmi2FMUstate) -> fmi2Status {
    with(c, "fmi2SetFMUstate", |comp| {
        if state.is_null() {
            return null_arg(comp, "fmi2SetFMUstate", "FMUstate");
        }
        let s = &*(state as *const Snapshot);
        let r = comp.inst.set_state(s);
        status_of(comp, r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(
    c: fmi2Component,
    state: *mut fmi2FMUstate,
) -> fmi2Status {
    with(c, "fmi2FreeFMUstate", |_comp| {
        if !state.is_null() && !(*state).is_null() {
            drop(Box::from_raw(*state as *mut Snapshot));
            *state = std::ptr::null_mut();
        }
        fmi2OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: fmi2Component,
    state: fmi2FMUstate,
    size: *mut usize,
) -> fmi2Status {
    with(c, "fmi2SerializedFMUstateSize", |comp| {
        if state.is_null() {
            return null_arg(comp, "fmi2SerializedFMUstateSize", "FMUstate");
        }
        if size.is_null() {
            return null_arg(comp, "fmi2SerializedFMUstateSize", "size");
        }
        match (*(state as *const Snapshot)).to_bytes() {
            Ok(b) => {
                *size = b.len();
                fmi2OK
            }
            Err(e) => comp.fail(&e),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: fmi2Component,
    state: fmi2FMUstate,
    serializedState: *mut fmi2Byte,
    size: usize,
) -> fmi2Status {
    with(c, "fmi2SerializeFMUstate", |comp| {
        if state.is_null() {
            return null_arg(comp, "fmi2SerializeFMUstate", "FMUstate");
        }
        let b = match (*(state as *const Snapshot)).to_bytes() {
            Ok(b) => b,
            Err(e) => return comp.fail(&e),
        };
        if b.len() > size {
            comp.log(
                fmi2Error,
                "logStatusError",
                &format!(
                    "fmi2SerializeFMUstate: buffer of {size} bytes, the state needs {} (fmi2SerializedFMUstateSize)",
                    b.len()
                ),
            );
            return fmi2Error;
        }
        let Some(dst) = slice_mut(serializedState as *mut u8, b.len()) else {
            return null_arg(comp, "fmi2SerializeFMUstate", "serializedState");
        };
        dst.copy_from_slice(&b);
        fmi2OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: fmi2Component,
    serializedState: *const fmi2Byte,
    size: usize,
    state: *mut fmi2FMUstate,
) -> fmi2Status {
    with(c, "fmi2DeSerializeFMUstate", |comp| {
        if state.is_null() {
            return null_arg(comp, "fmi2DeSerializeFMUstate", "FMUstate");
        }
        let Some(src) = slice(serializedState as *const u8, size) else {
            return null_arg(comp, "fmi2DeSerializeFMUstate", "serializedState");
        };
        match Snapshot::from_bytes(src) {
            Ok(s) => {
                if !(*state).is_null() {
                    *((*state) as *mut Snapshot) = s;
                } else {
                    *state = Box::into_raw(Box::new(s)) as fmi2FMUstate;
                }
                fmi2OK
            }
            Err(e) => comp.fail(&e),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: fmi2Component,
    _vUnknown_ref: *const fmi2ValueReference,
    _nUnknown: usize,
    _vKnown_ref: *const fmi2ValueReference,
    _nKnown: usize,
    _dvKnown: *const fmi2Real,
    _dvUnknown: *mut fmi2Real,
) -> fmi2Status {
    unsupported(c, "fmi2GetDirectionalDerivative")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    _nvr: usize,
    _order: *const fmi2Integer,
    _value: *const fmi2Real,
) -> fmi2Status {
    unsupported(c, "fmi2SetRealInputDerivatives")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    _nvr: usize,
    _order: *const fmi2Integer,
    _value: *mut fmi2Real,
) -> fmi2Status {
    unsupported(c, "fmi2GetRealOutputDerivatives")
}

fn unsupported(c: fmi2Component, call: &str) -> fmi2Status {
    with(c, call, |comp| {
        comp.log(
            fmi2Error,
            "logStatusError",
            &format!(
                "{call}: not provided by this FMU (see its model description's capability flags)"
            ),
        );
        fmi2Error
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(
    c: fmi2Component,
    currentCommunicationPoint: fmi2Real,
    communicationStepSize: fmi2Real,
    _noSetFMUStatePriorToCurrentPoint: fmi2Boolean,
) -> fmi2Status {
    with(c, "fmi2DoStep", |comp| {
        let r = comp
            .inst
            .do_step(currentCommunicationPoint, communicationStepSize);
        status_of(comp, r)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: fmi2Component) -> fmi2Status {
    with(c, "fmi2CancelStep", |comp| {
        comp.log(
            fmi2Error,
            "logStatusError",
            "fmi2CancelStep: doStep never returns fmi2Pending here",
        );
        fmi2Error
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(
    c: fmi2Component,
    _s: c_int,
    _value: *mut fmi2Status,
) -> fmi2Status {
    unsupported(c, "fmi2GetStatus")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(
    c: fmi2Component,
    s: c_int,
    value: *mut fmi2Real,
) -> fmi2Status {
    with(c, "fmi2GetRealStatus", |comp| {
        if value.is_null() {
            return null_arg(comp, "fmi2GetRealStatus", "value");
        }
        if s != fmi2LastSuccessfulTime {
            comp.log(
                fmi2Discard,
                "logStatusDiscard",
                &format!("fmi2GetRealStatus: status kind {s}: only fmi2LastSuccessfulTime (2)"),
            );
            return fmi2Discard;
        }
        *value = comp.inst.time_s();
        fmi2OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: fmi2Component,
    _s: c_int,
    _value: *mut fmi2Integer,
) -> fmi2Status {
    unsupported(c, "fmi2GetIntegerStatus")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: fmi2Component,
    s: c_int,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    with(c, "fmi2GetBooleanStatus", |comp| {
        if value.is_null() {
            return null_arg(comp, "fmi2GetBooleanStatus", "value");
        }
        if s != fmi2Terminated {
            comp.log(
                fmi2Discard,
                "logStatusDiscard",
                &format!("fmi2GetBooleanStatus: status kind {s}: only fmi2Terminated (3)"),
            );
            return fmi2Discard;
        }
        *value = 0;
        fmi2OK
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: fmi2Component,
    _s: c_int,
    _value: *mut fmi2String,
) -> fmi2Status {
    unsupported(c, "fmi2GetStringStatus")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_uris() {
        assert_eq!(
            path_of_file_uri("file:///tmp/a%20b/res").unwrap(),
            std::path::PathBuf::from("/tmp/a b/res")
        );
        assert_eq!(
            path_of_file_uri("file:/tmp/x").unwrap(),
            std::path::PathBuf::from("/tmp/x")
        );
        assert_eq!(
            path_of_file_uri("file://localhost/tmp/x").unwrap(),
            std::path::PathBuf::from("/tmp/x")
        );
        assert!(path_of_file_uri("http://h/x").is_none());
        assert!(path_of_file_uri("file://otherhost/x").is_none());
        assert!(path_of_file_uri("file:///bad%zz").is_none());
        assert!(path_of_file_uri("file:///bad%2").is_some());
    }
}
