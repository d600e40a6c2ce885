//! Reads every `modelDescription/<ModelIdentifier>.xml` (the source of truth for the FMUs'
//! variables) and generates the Rust value-reference tables into `$OUT_DIR/fmu_specs.rs`.
//! The FMU code names variables only through these generated constants, so a variable that the
//! code uses and the XML lacks fails the build. The script also checks the XML's internal
//! consistency (unique names and value references, derivatives pointing at states, ModelStructure
//! referring to existing variables of the right causality) and panics on any violation.

use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;

#[derive(Debug, Default, Clone)]
struct Var {
    tag: String,
    name: String,
    vr: u32,
    causality: String,
    variability: String,
    initial: String,
    start: Option<String>,
    min: Option<String>,
    max: Option<String>,
    unit: Option<String>,
    declared_type: Option<String>,
    clocks: Vec<u32>,
    derivative: Option<u32>,
    interval_decimal: Option<String>,
    interval_variability: Option<String>,
    supports_fraction: bool,
    reinit: bool,
    description: String,
}

#[derive(Debug, Default)]
struct Md {
    file: String,
    model_name: String,
    description: String,
    token: String,
    me_id: Option<String>,
    cs_id: Option<String>,
    has_event_mode: bool,
    might_return_early: bool,
    /// providesDirectionalDerivatives / providesAdjointDerivatives per interface (ME, CS)
    directional: Vec<bool>,
    adjoint: Vec<bool>,
    version: Option<String>,
    has_generation_date: bool,
    /// Float64Type name -> unit
    float_types: BTreeMap<String, Option<String>>,
    units: BTreeSet<String>,
    fixed_internal_step: Option<String>,
    log_categories: Vec<(String, String)>,
    enum_items: BTreeMap<String, Vec<(String, i64, String)>>,
    vars: Vec<Var>,
    outputs: Vec<(u32, Option<Vec<u32>>)>,
    derivatives: Vec<(u32, Option<Vec<u32>>)>,
    initial_unknowns: Vec<(u32, Option<Vec<u32>>)>,
    /// dependenciesKind per ModelStructure element (element tag, vr, kinds)
    kinds: Vec<(String, u32, Vec<String>)>,
    clocked_states: Vec<u32>,
    event_indicators: Vec<u32>,
    default_stop: Option<String>,
    default_step: Option<String>,
    default_start: Option<String>,
    /// the attributes of fmiModelDescription, ModelExchange and CoSimulation (for the FMI 2.0
    /// description, which is generated from this one)
    header: BTreeMap<String, String>,
    me_attrs: BTreeMap<String, String>,
    cs_attrs: BTreeMap<String, String>,
    /// Unit name -> BaseUnit attributes; Float64Type name -> its attributes
    unit_defs: Vec<(String, BTreeMap<String, String>)>,
    float_type_attrs: Vec<BTreeMap<String, String>>,
}

fn unescape(s: &str) -> String {
    s.replace("&lt;", "<").replace("&gt;", ">").replace("&quot;", "\"").replace("&apos;", "'").replace("&amp;", "&")
}

fn attrs(e: &BytesStart) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    for a in e.attributes() {
        let a = a.expect("malformed XML attribute");
        let k = a.key.as_ref().to_string();
        let v = unescape(&a.value);
        m.insert(k, v);
    }
    m
}

fn vr_list(s: &str) -> Vec<u32> {
    s.split_whitespace().map(|x| x.parse().expect("value reference list must hold integers")).collect()
}

fn parse(path: &Path) -> Md {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = Reader::from_str(&text);
    let mut md = Md { file: path.file_name().unwrap().to_string_lossy().to_string(), ..Default::default() };
    let mut in_vars = false;
    let mut in_structure = false;
    let mut cur_enum: Option<String> = None;
    loop {
        let ev = reader.read_event().unwrap_or_else(|e| panic!("{}: XML error: {e}", md.file));
        let (e, empty) = match &ev {
            Event::Start(e) => (e.clone(), false),
            Event::Empty(e) => (e.clone(), true),
            Event::End(e) => {
                match e.name().as_ref() {
                    "ModelVariables" => in_vars = false,
                    "ModelStructure" => in_structure = false,
                    "EnumerationType" => cur_enum = None,
                    _ => {}
                }
                continue;
            }
            Event::Eof => break,
            _ => continue,
        };
        let name = e.name().as_ref().to_string();
        let a = attrs(&e);
        let get = |k: &str| a.get(k).cloned();
        match name.as_str() {
            "fmiModelDescription" => {
                assert_eq!(get("fmiVersion").as_deref(), Some("3.0"), "{}: fmiVersion must be 3.0", md.file);
                md.model_name = get("modelName").expect("modelName");
                md.description = get("description").unwrap_or_default();
                md.token = get("instantiationToken").expect("instantiationToken");
                md.version = get("version");
                md.has_generation_date = a.contains_key("generationDateAndTime");
                md.header = a.clone();
            }
            "ModelExchange" | "CoSimulation" => {
                if name == "ModelExchange" {
                    md.me_attrs = a.clone();
                    md.me_id = get("modelIdentifier");
                } else {
                    md.cs_attrs = a.clone();
                    md.cs_id = get("modelIdentifier");
                    md.has_event_mode = get("hasEventMode").as_deref() == Some("true");
                    md.might_return_early = get("mightReturnEarlyFromDoStep").as_deref() == Some("true");
                    md.fixed_internal_step = get("fixedInternalStepSize");
                }
                md.directional.push(get("providesDirectionalDerivatives").as_deref() == Some("true"));
                md.adjoint.push(get("providesAdjointDerivatives").as_deref() == Some("true"));
            }
            "Unit" => {
                md.units.insert(get("name").expect("Unit name"));
                md.unit_defs.push((get("name").unwrap(), BTreeMap::new()));
            }
            "BaseUnit" => {
                md.unit_defs.last_mut().expect("BaseUnit outside Unit").1 = a.clone();
            }
            "Float64Type" | "Float32Type" => {
                md.float_types.insert(get("name").expect("Float64Type name"), get("unit"));
                md.float_type_attrs.push(a.clone());
            }
            "Category" => md.log_categories.push((get("name").expect("Category name"), get("description").unwrap_or_default())),
            "DefaultExperiment" => {
                md.default_stop = get("stopTime");
                md.default_step = get("stepSize");
                md.default_start = get("startTime");
            }
            "EnumerationType" => {
                let n = get("name").expect("EnumerationType name");
                md.enum_items.insert(n.clone(), vec![]);
                if !empty {
                    cur_enum = Some(n);
                }
            }
            "Item" => {
                let n = cur_enum.clone().expect("Item outside EnumerationType");
                let v: i64 = get("value").expect("Item value").parse().expect("Item value must be an integer");
                md.enum_items.get_mut(&n).unwrap().push((get("name").unwrap(), v, get("description").unwrap_or_default()));
            }
            "ModelVariables" => in_vars = true,
            "ModelStructure" => in_structure = true,
            t if in_vars
                && [
                    "Float32",
                    "Float64",
                    "Int8",
                    "UInt8",
                    "Int16",
                    "UInt16",
                    "Int32",
                    "UInt32",
                    "Int64",
                    "UInt64",
                    "Boolean",
                    "String",
                    "Binary",
                    "Enumeration",
                    "Clock",
                ]
                .contains(&t) =>
            {
                let causality = get("causality").unwrap_or_else(|| "local".into());
                let variability =
                    get("variability").unwrap_or_else(|| if t == "Float64" || t == "Float32" { "continuous".into() } else { "discrete".into() });
                let initial = get("initial").unwrap_or_else(|| match (causality.as_str(), variability.as_str()) {
                    (_, "constant") => "exact".into(),
                    ("parameter", _) | ("input", _) | ("structuralParameter", _) => "exact".into(),
                    ("independent", _) => "none".into(),
                    _ => "calculated".into(),
                });
                md.vars.push(Var {
                    tag: t.to_string(),
                    name: get("name").expect("variable name"),
                    vr: get("valueReference").expect("valueReference").parse().expect("valueReference must be an integer"),
                    causality,
                    variability,
                    initial,
                    start: get("start"),
                    min: get("min"),
                    max: get("max"),
                    // a unit given by the declared type (Float64Type unit=...) counts as the variable's
                    unit: get("unit").or_else(|| get("declaredType").and_then(|d| md.float_types.get(&d).cloned().flatten())),
                    declared_type: get("declaredType"),
                    clocks: get("clocks").map(|s| vr_list(&s)).unwrap_or_default(),
                    derivative: get("derivative").map(|s| s.parse().expect("derivative must be an integer")),
                    interval_decimal: get("intervalDecimal"),
                    interval_variability: get("intervalVariability"),
                    supports_fraction: get("supportsFraction").as_deref() == Some("true"),
                    reinit: get("reinit").as_deref() == Some("true"),
                    description: get("description").unwrap_or_default(),
                });
            }
            t if in_structure => {
                let vr: u32 = get("valueReference").expect("ModelStructure element needs valueReference").parse().unwrap();
                let deps = get("dependencies").map(|s| vr_list(&s));
                if let Some(k) = get("dependenciesKind") {
                    let kinds: Vec<String> = k.split_whitespace().map(String::from).collect();
                    assert_eq!(
                        Some(kinds.len()),
                        deps.as_ref().map(|d| d.len()),
                        "{}: {t} {vr}: dependenciesKind needs dependencies of the same length",
                        md.file
                    );
                    md.kinds.push((t.to_string(), vr, kinds));
                }
                match t {
                    "Output" => md.outputs.push((vr, deps)),
                    "ContinuousStateDerivative" => md.derivatives.push((vr, deps)),
                    "InitialUnknown" => md.initial_unknowns.push((vr, deps)),
                    "ClockedState" => md.clocked_states.push(vr),
                    "EventIndicator" => md.event_indicators.push(vr),
                    other => panic!("{}: unknown ModelStructure element {other}", md.file),
                }
            }
            _ => {}
        }
    }
    md
}

fn check(md: &Md) {
    let f = &md.file;
    let stem = f.trim_end_matches(".xml");
    for id in md.me_id.iter().chain(md.cs_id.iter()) {
        assert_eq!(id, stem, "{f}: modelIdentifier {id} must equal the file name");
    }
    assert!(md.me_id.is_some() || md.cs_id.is_some(), "{f}: no interface type");
    assert_eq!(md.version.as_deref(), Some(env!("CARGO_PKG_VERSION")), "{f}: version must be the crate version (Cargo.toml)");
    assert!(!md.has_generation_date, "{f}: generationDateAndTime is filled in by `sdrelay fmu` (from the commit date), not written in the source");
    assert!(md.directional.iter().all(|d| *d == md.directional[0]), "{f}: providesDirectionalDerivatives must be the same for every interface");
    assert!(md.adjoint.iter().all(|d| *d == md.adjoint[0]), "{f}: providesAdjointDerivatives must be the same for every interface");
    assert!(!md.adjoint[0] || md.directional[0], "{f}: adjoint derivatives are computed from the directional ones");
    assert!(!md.might_return_early || md.has_event_mode, "{f}: early return is used only with Event Mode (at time events)");
    let mut names = BTreeSet::new();
    let mut vrs = BTreeMap::new();
    for v in &md.vars {
        if let Some(u) = &v.unit {
            assert!(md.units.contains(u), "{f}: {}: unit {u} is not in UnitDefinitions", v.name);
        }
        if v.tag.starts_with("Float") {
            if let Some(t) = &v.declared_type {
                assert!(md.float_types.contains_key(t), "{f}: {}: unknown Float64Type {t}", v.name);
            }
        }
        assert!(names.insert(v.name.clone()), "{f}: duplicate variable name {}", v.name);
        assert!(vrs.insert(v.vr, v.clone()).is_none(), "{f}: duplicate valueReference {}", v.vr);
        if v.tag == "Enumeration" {
            let t = v.declared_type.as_ref().unwrap_or_else(|| panic!("{f}: {} needs declaredType", v.name));
            assert!(md.enum_items.contains_key(t), "{f}: unknown EnumerationType {t}");
        }
        if v.initial == "calculated" {
            assert!(v.start.is_none(), "{f}: {} has initial=calculated and a start value", v.name);
        }
        if ["parameter", "input"].contains(&v.causality.as_str()) || v.variability == "constant" {
            assert!(v.start.is_some() || v.tag == "Clock", "{f}: {} needs a start value", v.name);
        }
    }
    let var = |vr: u32| vrs.get(&vr).unwrap_or_else(|| panic!("{f}: ModelStructure refers to unknown valueReference {vr}"));
    for v in &md.vars {
        if let Some(d) = v.derivative {
            let s = var(d);
            assert_eq!(s.variability, "continuous", "{f}: derivative of non-continuous {}", s.name);
        }
        for c in &v.clocks {
            assert_eq!(var(*c).tag, "Clock", "{f}: {} lists a non-clock in clocks", v.name);
        }
    }
    let outputs: BTreeSet<u32> = md.vars.iter().filter(|v| v.causality == "output").map(|v| v.vr).collect();
    let listed: BTreeSet<u32> = md.outputs.iter().map(|o| o.0).collect();
    assert_eq!(outputs, listed, "{f}: ModelStructure Outputs must list exactly the outputs");
    for (vr, deps) in md.outputs.iter().chain(md.derivatives.iter()).chain(md.initial_unknowns.iter()) {
        var(*vr);
        for d in deps.iter().flatten() {
            var(*d);
        }
    }
    for (vr, _) in &md.derivatives {
        assert!(var(*vr).derivative.is_some(), "{f}: ContinuousStateDerivative {vr} has no derivative attribute");
    }
    // dependenciesKind (FMI 3.0, 2.4.8): constant/fixed/tunable/discrete only for floating-point
    // unknowns, and not for InitialUnknowns beyond constant
    for (tag, vr, kinds) in &md.kinds {
        let float = var(*vr).tag.starts_with("Float");
        for k in kinds {
            assert!(["dependent", "constant", "fixed", "tunable", "discrete"].contains(&k.as_str()), "{f}: {tag} {vr}: unknown dependenciesKind {k}");
            assert!(k == "dependent" || float, "{f}: {tag} {vr}: dependenciesKind {k} needs a floating-point unknown");
            assert!(tag != "InitialUnknown" || ["dependent", "constant"].contains(&k.as_str()), "{f}: InitialUnknown {vr}: dependenciesKind {k}");
        }
    }
    if md.directional[0] {
        for (vr, deps) in md.outputs.iter().chain(md.derivatives.iter()) {
            assert!(
                deps.is_some(),
                "{f}: with providesDirectionalDerivatives every Output and ContinuousStateDerivative lists its dependencies ({vr} does not)"
            );
        }
    }
    let derivs: BTreeSet<u32> = md.vars.iter().filter(|v| v.derivative.is_some()).map(|v| v.vr).collect();
    let listed: BTreeSet<u32> = md.derivatives.iter().map(|o| o.0).collect();
    if md.me_id.is_some() {
        assert_eq!(derivs, listed, "{f}: every derivative must be a ContinuousStateDerivative");
    }
}

fn konst(name: &str) -> String {
    let mut s = String::new();
    let mut last_us = true;
    for c in name.chars() {
        if c.is_ascii_alphanumeric() {
            s.push(c.to_ascii_uppercase());
            last_us = false;
        } else if !last_us {
            s.push('_');
            last_us = true;
        }
    }
    while s.ends_with('_') {
        s.pop();
    }
    s
}

fn snake(id: &str) -> String {
    let mut s = String::new();
    for (i, c) in id.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                s.push('_');
            }
            s.push(c.to_ascii_lowercase());
        } else {
            s.push(c);
        }
    }
    s
}

fn opt_f64(s: &Option<String>) -> String {
    match s {
        Some(x) => format!("Some({:?}f64)", x.parse::<f64>().unwrap_or_else(|_| panic!("not a number: {x}"))),
        None => "None".into(),
    }
}

fn deps_code(list: &[(u32, Option<Vec<u32>>)]) -> String {
    let mut s = String::from("&[");
    for (vr, d) in list {
        match d {
            Some(d) => write!(s, "({vr}, Some(&{d:?})), ").unwrap(),
            None => write!(s, "({vr}, None), ").unwrap(),
        }
    }
    s.push(']');
    s
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// terminalsAndIcons.xml (FMI 3.0, 2.4.9): every input or output pair `<x>_I`, `<x>_Q` of the
/// same causality is one terminal `<x>` (matchingRule plug, members I and Q, variableKind
/// signal), so an importer can connect a complex baseband signal as one connector.
fn terminals_xml(md: &Md) -> String {
    let mut out = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<fmiTerminalsAndIcons fmiVersion=\"3.0\">\n  <Terminals>\n");
    for v in &md.vars {
        let Some(base) = v.name.strip_suffix("_I") else { continue };
        if !["input", "output"].contains(&v.causality.as_str()) {
            continue;
        }
        let Some(q) = md.vars.iter().find(|w| w.name == format!("{base}_Q") && w.causality == v.causality) else { continue };
        let what = v.description.strip_suffix(", in-phase").unwrap_or(&v.description);
        writeln!(
            out,
            "    <Terminal name=\"{base}\" matchingRule=\"plug\" terminalKind=\"_sdrelay_ComplexBaseband\" description=\"{} ({}: I and Q)\">",
            xml_escape(what),
            v.causality
        )
        .unwrap();
        for (var, member) in [(v, "I"), (q, "Q")] {
            writeln!(out, "      <TerminalMemberVariable variableName=\"{}\" memberName=\"{member}\" variableKind=\"signal\"/>", var.name).unwrap();
        }
        out.push_str("    </Terminal>\n");
    }
    out.push_str("  </Terminals>\n</fmiTerminalsAndIcons>\n");
    out
}

/// The FMI 2.0 type element of a 3.0 variable type (None: not representable in FMI 2.0).
fn fmi2_type(tag: &str) -> Option<&'static str> {
    match tag {
        "Float64" | "Float32" => Some("Real"),
        "Int8" | "UInt8" | "Int16" | "UInt16" | "Int32" => Some("Integer"),
        "Boolean" => Some("Boolean"),
        "Enumeration" => Some("Enumeration"),
        "String" => Some("String"),
        _ => None,
    }
}

/// The FMI 2.0 modelDescription generated from the 3.0 one (the 3.0 file is the only source):
/// the same variables, value references, start values, ranges, units (through SimpleTypes),
/// enumeration items (Integer-valued in 2.0: the same names and values), ModelStructure with
/// 1-based ScalarVariable indices (the states in the order of the 3.0
/// ContinuousStateDerivative elements, which is the 2.0 state vector order), metadata and
/// generationDateAndTime. None for an FMU that needs FMI 3.0 (Clocks, 64-bit integers).
fn fmi2_xml(md: &Md) -> Option<String> {
    if md.vars.iter().any(|v| fmi2_type(&v.tag).is_none()) {
        return None;
    }
    let index: BTreeMap<u32, usize> = md.vars.iter().enumerate().map(|(i, v)| (v.vr, i + 1)).collect();
    let attr = |k: &str, v: &str| format!(" {k}=\"{}\"", xml_escape(v));
    let mut o = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<fmiModelDescription\n  fmiVersion=\"2.0\"");
    for k in ["modelName", "description", "version", "author", "license", "copyright", "generationTool"] {
        if let Some(v) = md.header.get(k) {
            write!(o, "\n ").unwrap();
            o.push_str(&attr(k, v));
        }
    }
    write!(
        o,
        "\n  guid=\"{}\"\n  variableNamingConvention=\"flat\"\n  numberOfEventIndicators=\"{}\">\n\n",
        xml_escape(&md.token),
        md.event_indicators.len()
    )
    .unwrap();
    let directional = if md.directional[0] { " providesDirectionalDerivative=\"true\"" } else { "" };
    let state_flags = |a: &BTreeMap<String, String>| {
        format!(
            " canGetAndSetFMUstate=\"{}\" canSerializeFMUstate=\"{}\"",
            a.get("canGetAndSetFMUState").map_or("false", |s| s),
            a.get("canSerializeFMUState").map_or("false", |s| s)
        )
    };
    if let Some(id) = &md.me_id {
        let needs = md.me_attrs.get("needsCompletedIntegratorStep").is_some_and(|s| s == "false");
        writeln!(
            o,
            "  <ModelExchange modelIdentifier=\"{id}\"{}{}{directional}/>\n",
            if needs { " completedIntegratorStepNotNeeded=\"true\"" } else { "" },
            state_flags(&md.me_attrs)
        )
        .unwrap();
    }
    if let Some(id) = &md.cs_id {
        let variable = md.cs_attrs.get("canHandleVariableCommunicationStepSize").map_or("false", |s| s);
        writeln!(
            o,
            "  <CoSimulation modelIdentifier=\"{id}\" canHandleVariableCommunicationStepSize=\"{variable}\"{}{directional}/>\n",
            state_flags(&md.cs_attrs)
        )
        .unwrap();
    }
    if !md.unit_defs.is_empty() {
        o.push_str("  <UnitDefinitions>\n");
        for (name, base) in &md.unit_defs {
            let b: String = base.iter().map(|(k, v)| attr(k, v)).collect();
            writeln!(o, "    <Unit name=\"{}\"><BaseUnit{b}/></Unit>", xml_escape(name)).unwrap();
        }
        o.push_str("  </UnitDefinitions>\n\n");
    }
    if !md.float_type_attrs.is_empty() || !md.enum_items.is_empty() {
        o.push_str("  <TypeDefinitions>\n");
        for t in &md.float_type_attrs {
            let real: String = t.iter().filter(|(k, _)| *k != "name").map(|(k, v)| attr(k, v)).collect();
            writeln!(o, "    <SimpleType name=\"{}\"><Real{real}/></SimpleType>", xml_escape(&t["name"])).unwrap();
        }
        for (name, items) in &md.enum_items {
            writeln!(o, "    <SimpleType name=\"{}\">\n      <Enumeration>", xml_escape(name)).unwrap();
            for (item, value, desc) in items {
                writeln!(o, "        <Item name=\"{}\" value=\"{value}\" description=\"{}\"/>", xml_escape(item), xml_escape(desc)).unwrap();
            }
            o.push_str("      </Enumeration>\n    </SimpleType>\n");
        }
        o.push_str("  </TypeDefinitions>\n\n");
    }
    if !md.log_categories.is_empty() {
        o.push_str("  <LogCategories>\n");
        for (name, desc) in &md.log_categories {
            writeln!(o, "    <Category name=\"{}\" description=\"{}\"/>", xml_escape(name), xml_escape(desc)).unwrap();
        }
        o.push_str("  </LogCategories>\n\n");
    }
    let mut de = String::new();
    for (k, v) in [("startTime", &md.default_start), ("stopTime", &md.default_stop), ("stepSize", &md.default_step)] {
        if let Some(v) = v {
            de.push_str(&attr(k, v));
        }
    }
    if !de.is_empty() {
        writeln!(o, "  <DefaultExperiment{de}/>\n").unwrap();
    }
    o.push_str("  <ModelVariables>\n");
    for (i, v) in md.vars.iter().enumerate() {
        let ty = fmi2_type(&v.tag).unwrap();
        write!(o, "    <!-- {} -->\n    <ScalarVariable{}{}", i + 1, attr("name", &v.name), attr("valueReference", &v.vr.to_string())).unwrap();
        if !v.description.is_empty() {
            o.push_str(&attr("description", &v.description));
        }
        write!(o, "{}{}", attr("causality", &v.causality), attr("variability", &v.variability)).unwrap();
        // 2.0 forbids initial on inputs and the independent variable; elsewhere the 3.0 value
        if !["input", "independent"].contains(&v.causality.as_str()) && v.variability != "constant" {
            o.push_str(&attr("initial", &v.initial));
        }
        o.push_str(">\n      <");
        o.push_str(ty);
        if let Some(t) = &v.declared_type {
            o.push_str(&attr("declaredType", t));
        }
        if let Some(d) = v.derivative {
            o.push_str(&attr("derivative", &index[&d].to_string()));
        }
        if v.reinit {
            o.push_str(" reinit=\"true\"");
        }
        for (k, x) in [("start", &v.start), ("min", &v.min), ("max", &v.max)] {
            if let Some(x) = x {
                o.push_str(&attr(k, x));
            }
        }
        o.push_str("/>\n    </ScalarVariable>\n");
    }
    o.push_str("  </ModelVariables>\n\n  <ModelStructure>\n");
    let kinds_of = |tag: &str, vr: u32| md.kinds.iter().find(|k| k.0 == tag && k.1 == vr).map(|k| k.2.join(" "));
    let unknowns = |o: &mut String, element: &str, tag: &str, list: &[(u32, Option<Vec<u32>>)], sorted: bool| {
        if list.is_empty() {
            return;
        }
        let mut list: Vec<_> = list.iter().collect();
        if sorted {
            list.sort_by_key(|(vr, _)| index[vr]);
        }
        writeln!(o, "    <{element}>").unwrap();
        for (vr, deps) in list {
            write!(o, "      <Unknown index=\"{}\"", index[vr]).unwrap();
            if let Some(d) = deps {
                let d: Vec<String> = d.iter().map(|x| index[x].to_string()).collect();
                write!(o, " dependencies=\"{}\"", d.join(" ")).unwrap();
                if let Some(k) = kinds_of(tag, *vr) {
                    write!(o, " dependenciesKind=\"{k}\"").unwrap();
                }
            }
            o.push_str("/>\n");
        }
        writeln!(o, "    </{element}>").unwrap();
    };
    unknowns(&mut o, "Outputs", "Output", &md.outputs, true);
    // the order of Derivatives is the order of the state vector: kept as in the 3.0 source
    unknowns(&mut o, "Derivatives", "ContinuousStateDerivative", &md.derivatives, false);
    unknowns(&mut o, "InitialUnknowns", "InitialUnknown", &md.initial_unknowns, true);
    o.push_str("  </ModelStructure>\n</fmiModelDescription>\n");
    Some(o)
}

fn kinds_code(md: &Md) -> String {
    let mut s = String::from("&[");
    for (tag, vr, kinds) in &md.kinds {
        if tag == "InitialUnknown" {
            continue;
        }
        let codes: Vec<i32> = kinds
            .iter()
            .map(|k| match k.as_str() {
                "constant" => 1,
                "fixed" => 2,
                "tunable" => 3,
                "discrete" => 4,
                _ => 5,
            })
            .collect();
        write!(s, "({vr}, &{codes:?}), ").unwrap();
    }
    s.push(']');
    s
}

fn main() {
    println!("cargo:rerun-if-changed=modelDescription");
    println!("cargo:rerun-if-changed=build.rs");
    let mut files: Vec<_> = std::fs::read_dir("modelDescription")
        .expect("modelDescription/ directory")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "xml"))
        .collect();
    files.sort();
    let mut out = String::from("// @generated by build.rs from modelDescription/*.xml: do not edit.\n\n");
    let mut ids = vec![];
    let out_dir = std::path::PathBuf::from(std::env::var("OUT_DIR").unwrap());
    for p in &files {
        println!("cargo:rerun-if-changed={}", p.display());
        let md = parse(p);
        check(&md);
        let id = md.me_id.clone().or(md.cs_id.clone()).unwrap();
        let m = snake(&id);
        ids.push((m.clone(), id.clone()));
        // packed as it is but for generationDateAndTime, which `sdrelay fmu` inserts after
        // generationTool (the commit date, read at packaging time: stamped here, it would make
        // cargo rebuild the library after every commit)
        assert!(std::fs::read_to_string(p).unwrap().contains("generationTool=\""), "{}: fmiModelDescription needs generationTool", md.file);
        let packed = Path::new(&std::env::var("CARGO_MANIFEST_DIR").unwrap()).join(p);
        let terminals = out_dir.join(format!("{id}.terminalsAndIcons.xml"));
        std::fs::write(&terminals, terminals_xml(&md)).unwrap();
        let fmi2 = fmi2_xml(&md).map(|x| {
            let f = out_dir.join(format!("{id}.fmi2.modelDescription.xml"));
            std::fs::write(&f, x).unwrap();
            format!("Some(include_str!({:?}))", f.display().to_string())
        });
        writeln!(out, "/// Value references and metadata of `{id}` (from {}).", md.file).unwrap();
        writeln!(out, "#[allow(dead_code)]\npub mod {m} {{").unwrap();
        writeln!(out, "    use super::*;").unwrap();
        for v in &md.vars {
            writeln!(out, "    /// `{}`: {}", v.name, v.description.replace('\n', " ").replace('[', "\\[").replace(']', "\\]")).unwrap();
            writeln!(out, "    pub const {}: u32 = {};", konst(&v.name), v.vr).unwrap();
        }
        writeln!(out, "    pub static VARIABLES: &[VarInfo] = &[").unwrap();
        for v in &md.vars {
            let start = match (&v.start, v.tag.as_str()) {
                (None, _) => "None".to_string(),
                (Some(s), "Boolean") => format!("Some({})", if s == "true" || s == "1" { 1.0 } else { 0.0 }),
                (Some(s), "String") => {
                    let _ = s;
                    "None".into()
                }
                (Some(s), _) => format!("Some({:?}f64)", s.parse::<f64>().unwrap_or_else(|_| panic!("{}: bad start {s}", v.name))),
            };
            let ty = match v.tag.as_str() {
                "Float64" | "Float32" | "Int8" | "UInt8" | "Int16" | "UInt16" | "Int32" | "UInt32" | "Int64" | "UInt64" | "Boolean"
                | "Enumeration" | "Clock" | "String" | "Binary" => v.tag.clone(),
                _ => unreachable!(),
            };
            let caus = match v.causality.as_str() {
                "parameter" => "Parameter",
                "calculatedParameter" => "CalculatedParameter",
                "input" => "Input",
                "output" => "Output",
                "local" => "Local",
                "independent" => "Independent",
                "structuralParameter" => "StructuralParameter",
                c => panic!("unknown causality {c}"),
            };
            let var = match v.variability.as_str() {
                "constant" => "Constant",
                "fixed" => "Fixed",
                "tunable" => "Tunable",
                "discrete" => "Discrete",
                "continuous" => "Continuous",
                c => panic!("unknown variability {c}"),
            };
            let init = match v.initial.as_str() {
                "exact" => "Exact",
                "approx" => "Approx",
                "calculated" => "Calculated",
                _ => "None",
            };
            writeln!(
                out,
                "        VarInfo {{ name: {:?}, vr: {}, ty: Ty::{ty}, causality: Causality::{caus}, variability: Variability::{var}, initial: Initial::{init}, start: {start}, min: {}, max: {}, unit: {:?}, declared_type: {:?}, clocks: &{:?}, derivative: {:?}, interval: {}, supports_fraction: {}, description: {:?} }},",
                v.name,
                v.vr,
                opt_f64(&v.min),
                opt_f64(&v.max),
                v.unit,
                v.declared_type,
                v.clocks,
                v.derivative,
                opt_f64(&v.interval_decimal),
                v.supports_fraction,
                v.description
            )
            .unwrap();
            let _ = &v.interval_variability;
        }
        writeln!(out, "    ];").unwrap();
        // states in the order of the ContinuousStateDerivative elements
        let states: Vec<u32> = md.derivatives.iter().map(|(d, _)| md.vars.iter().find(|v| v.vr == *d).unwrap().derivative.unwrap()).collect();
        let derivs: Vec<u32> = md.derivatives.iter().map(|d| d.0).collect();
        let mut enums = String::from("&[");
        for (n, items) in &md.enum_items {
            write!(enums, "({n:?}, &[").unwrap();
            for (iname, val, desc) in items {
                write!(enums, "({iname:?}, {val}, {desc:?}), ").unwrap();
            }
            enums.push_str("]), ");
        }
        enums.push(']');
        writeln!(
            out,
            "    pub static SPEC: ModelSpec = ModelSpec {{\n        model_identifier: {id:?},\n        model_name: {:?},\n        description: {:?},\n        instantiation_token: {:?},\n        model_exchange: {},\n        co_simulation: {},\n        has_event_mode: {},\n        might_return_early: {},\n        provides_directional_derivatives: {},\n        provides_adjoint_derivatives: {},\n        fixed_internal_step_size: {},\n        log_categories: &{:?},\n        enumerations: {enums},\n        variables: VARIABLES,\n        states: &{states:?},\n        derivatives: &{derivs:?},\n        outputs: {},\n        derivative_deps: {},\n        initial_unknowns: {},\n        dependency_kinds: {},\n        clocked_states: &{:?},\n        n_event_indicators: {},\n        default_stop_time: {},\n        default_step_size: {},\n        xml: include_str!({:?}),\n        terminals_xml: include_str!({:?}),\n        fmi2_xml: {},\n    }};",
            md.model_name,
            md.description,
            md.token,
            md.me_id.is_some(),
            md.cs_id.is_some(),
            md.has_event_mode,
            md.might_return_early,
            md.directional[0],
            md.adjoint[0],
            opt_f64(&md.fixed_internal_step),
            md.log_categories,
            deps_code(&md.outputs),
            deps_code(&md.derivatives),
            deps_code(&md.initial_unknowns),
            kinds_code(&md),
            md.clocked_states,
            md.event_indicators.len(),
            opt_f64(&md.default_stop),
            opt_f64(&md.default_step),
            packed.display().to_string(),
            terminals.display().to_string(),
            fmi2.unwrap_or_else(|| "None".into())
        )
        .unwrap();
        writeln!(out, "}}\n").unwrap();
    }
    writeln!(out, "/// Every FMU built from this library, in file-name order.").unwrap();
    writeln!(out, "pub static ALL_SPECS: &[&ModelSpec] = &[{}];", ids.iter().map(|(m, _)| format!("&{m}::SPEC")).collect::<Vec<_>>().join(", "))
        .unwrap();
    let dest = out_dir.join("fmu_specs.rs");
    std::fs::write(dest, out).unwrap();
}
