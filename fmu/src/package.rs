//! The FMU archive: `modelDescription.xml` (FMI 2.0 co-simulation), the shared library under
//! `binaries/linux64/` and the configuration under `resources/`, zipped with the `zip` crate.
//!
//! The model description is written by hand with `format!`: it is one fixed XML schema with a
//! few dozen variables, and every attribute value that comes from outside (names,
//! descriptions of the configuration) goes through [`xml_escape`].

use crate::instance::{starts, FmuError};
use crate::vars::{
    p, INPUTS, INPUT_VR0, OUTPUTS, OUTPUT_VR0, PARAM_VR0, REAL_PARAMS, UNITS, VR_HOLD_TEMPERATURES,
    VR_PISTONS,
};
use std::fmt::Write as _;
use std::io::{Seek, Write};
use twin::model::Evdp;
use twin::params::{self, Config};

/// Why an FMU could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PackageError {
    #[error(transparent)]
    Fmu(#[from] FmuError),
    #[error("FMI version {0}: only 2 is exported (FMI 3.0 is not implemented; see the README)")]
    Version(u32),
    #[error("writing the FMU archive")]
    Zip(#[source] zip::result::ZipError),
    #[error("writing the FMU archive")]
    Io(#[source] std::io::Error),
}

/// Escape a string for an XML attribute value.
pub fn xml_escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c if (c as u32) < 0x20 && c != '\t' && c != '\n' && c != '\r' => o.push(' '),
            c => o.push(c),
        }
    }
    o
}

/// A real number as the model description writes it (shortest exact form).
fn num(x: f64) -> String {
    format!("{x:e}")
}

/// The model description of the FMU for the configuration `config_text`.
pub fn model_description(config_text: &str, origin: &str) -> Result<String, FmuError> {
    let cfg = Config::from_toml_str(config_text, origin).map_err(|e| FmuError::Config {
        origin: origin.to_string(),
        source: Box::new(e),
    })?;
    let mp = params::estimate(&cfg).map_err(|e| FmuError::Config {
        origin: origin.to_string(),
        source: Box::new(e),
    })?;
    let model = Evdp::new(&mp).map_err(|e| FmuError::Model(Box::new(e)))?;
    let dt = model.dt;
    let s = starts(&cfg);
    let guid = crate::guid_of(config_text);
    let mut x = String::new();
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        x,
        r#"<fmiModelDescription fmiVersion="2.0" modelName="evdp_{name}" guid="{guid}" description="{desc}" author="evdp-twin" version="{ver}" generationTool="evdp-twin {ver} (evdp fmu export)" variableNamingConvention="structured" numberOfEventIndicators="0">"#,
        name = xml_escape(&cfg.name),
        desc = xml_escape(&format!(
            "evdp-twin digital twin of an electro-variable displacement pump, parameter set `{}` ({}); fixed step {} s",
            cfg.name, origin, dt
        )),
        ver = env!("CARGO_PKG_VERSION"),
    );
    let _ = writeln!(
        x,
        r#"  <CoSimulation modelIdentifier="{}" needsExecutionTool="false" canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="true" canSerializeFMUstate="true" providesDirectionalDerivative="false"/>"#,
        crate::MODEL_IDENTIFIER
    );
    x.push_str("  <UnitDefinitions>\n");
    const BASE: [&str; 8] = ["kg", "m", "s", "A", "K", "mol", "cd", "rad"];
    for (name, exps) in UNITS.iter() {
        let mut attrs = String::new();
        for (b, e) in BASE.iter().zip(exps) {
            if *e != 0 {
                let _ = write!(attrs, r#" {b}="{e}""#);
            }
        }
        let _ = writeln!(
            x,
            r#"    <Unit name="{}"><BaseUnit{attrs}/></Unit>"#,
            xml_escape(name)
        );
    }
    x.push_str("    <Unit name=\"1\"><BaseUnit/></Unit>\n  </UnitDefinitions>\n");
    x.push_str("  <LogCategories>\n    <Category name=\"logStatusError\" description=\"Errors: bad values, calls in the wrong state, failed steps\"/>\n    <Category name=\"logStatusDiscard\"/>\n    <Category name=\"logStatusFatal\"/>\n  </LogCategories>\n");
    let _ = writeln!(
        x,
        r#"  <DefaultExperiment startTime="0" stopTime="{}" stepSize="{}"/>"#,
        num(1000.0 * dt),
        num(dt)
    );
    x.push_str("  <ModelVariables>\n");
    let mut index = 0usize;
    let mut output_indices = Vec::new();
    let real = |x: &mut String,
                index: &mut usize,
                name: &str,
                vr: u32,
                causality: &str,
                variability: &str,
                initial: Option<&str>,
                desc: &str,
                unit: &str,
                start: Option<f64>| {
        *index += 1;
        let init = initial.map_or(String::new(), |i| format!(r#" initial="{i}""#));
        let st = start.map_or(String::new(), |v| format!(r#" start="{}""#, num(v)));
        let _ = writeln!(
            x,
            r#"    <!-- {index} --><ScalarVariable name="{}" valueReference="{vr}" description="{}" causality="{causality}" variability="{variability}"{init}><Real unit="{}"{st}/></ScalarVariable>"#,
            xml_escape(name),
            xml_escape(desc),
            xml_escape(unit)
        );
    };
    for (i, v) in INPUTS.iter().enumerate() {
        real(
            &mut x,
            &mut index,
            v.name,
            INPUT_VR0 + i as u32,
            "input",
            "continuous",
            None,
            &format!(
                "{} ({}; held over each communication step)",
                v.description, v.unit
            ),
            v.unit,
            Some(s.inputs[i]),
        );
    }
    for (i, v) in REAL_PARAMS.iter().enumerate() {
        real(
            &mut x,
            &mut index,
            v.name,
            PARAM_VR0 + i as u32,
            "parameter",
            "fixed",
            Some("exact"),
            &format!("{} ({}; applied at initialisation)", v.description, v.unit),
            v.unit,
            Some(s.real_params[i]),
        );
    }
    index += 1;
    let _ = writeln!(
        x,
        r#"    <!-- {index} --><ScalarVariable name="active.pistons" valueReference="{VR_PISTONS}" description="Piston count, 3..=15 (active parameter; applied at initialisation)" causality="parameter" variability="fixed" initial="exact"><Integer start="{}"/></ScalarVariable>"#,
        s.pistons
    );
    index += 1;
    let _ = writeln!(
        x,
        r#"    <!-- {index} --><ScalarVariable name="hold_temperatures" valueReference="{VR_HOLD_TEMPERATURES}" description="Freeze the thermal states (frequency-response runs at fixed temperature; applied at initialisation)" causality="parameter" variability="fixed" initial="exact"><Boolean start="false"/></ScalarVariable>"#
    );
    for (i, v) in OUTPUTS.iter().enumerate() {
        real(
            &mut x,
            &mut index,
            v.name,
            OUTPUT_VR0 + i as u32,
            "output",
            "continuous",
            None,
            &format!("TwinPrediction.{} ({})", v.name, v.unit),
            v.unit,
            None,
        );
        output_indices.push(index);
    }
    x.push_str("  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n");
    for i in &output_indices {
        let _ = writeln!(x, r#"      <Unknown index="{i}"/>"#);
    }
    x.push_str("    </Outputs>\n    <InitialUnknowns>\n");
    for i in &output_indices {
        let _ = writeln!(x, r#"      <Unknown index="{i}"/>"#);
    }
    x.push_str("    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>\n");
    debug_assert_eq!(p::INITIAL_TEMPERATURE + 1, REAL_PARAMS.len());
    Ok(x)
}

/// Write the FMU archive to `w`: the model description for `config_text`, `library` (the
/// bytes of `libevdp_fmu.so`) as `binaries/linux64/evdp_fmu.so` and the configuration as
/// `resources/config.toml`.
pub fn write_fmu<W: Write + Seek>(
    w: W,
    config_text: &str,
    origin: &str,
    library: &[u8],
    fmi_version: u32,
) -> Result<W, PackageError> {
    if fmi_version != 2 {
        return Err(PackageError::Version(fmi_version));
    }
    let md = model_description(config_text, origin)?;
    let mut z = zip::ZipWriter::new(w);
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .unix_permissions(0o644);
    let files: [(String, &[u8]); 3] = [
        ("modelDescription.xml".into(), md.as_bytes()),
        (
            format!("binaries/linux64/{}.so", crate::MODEL_IDENTIFIER),
            library,
        ),
        (
            format!("resources/{}", crate::CONFIG_RESOURCE),
            config_text.as_bytes(),
        ),
    ];
    for (name, bytes) in files {
        let o = if name.ends_with(".so") {
            opts.unix_permissions(0o755)
        } else {
            opts
        };
        z.start_file(name, o).map_err(PackageError::Zip)?;
        z.write_all(bytes).map_err(PackageError::Io)?;
    }
    z.finish().map_err(PackageError::Zip)
}
