//! `saner config show`, and how the deployment's settings file reaches every command: its
//! values are handed to the command as the flags they stand for, wherever the command has
//! that flag and the command line did not give it ([`parse`]).

use super::Cli;
use super::serve::ServeArgs;
use crate::config::{self, ConfigFile, KEYS, Key};
use anyhow::Context;
use clap::parser::ValueSource;
use clap::{ArgMatches, Args, CommandFactory, FromArgMatches, Subcommand, ValueEnum};
use std::ffi::OsString;
use std::path::{Path, PathBuf};

#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Print the deployment's settings in effect, as a saner.toml would hold them, with where
    /// each came from: a flag, the settings file, the environment or the default. Takes
    /// `saner serve`'s flags, to show what a flag would change.
    Show(ShowArgs),
}

#[derive(Debug, Args)]
pub struct ShowArgs {
    #[command(flatten)]
    pub agent: ServeArgs,
}

/// A command line, parsed with the settings file applied.
#[derive(Debug)]
pub struct Parsed {
    pub cli: Cli,
    /// The settings file read, if any.
    pub file: Option<ConfigFile>,
    /// The keys whose values the command took from the file.
    pub applied: Vec<&'static Key>,
    /// Of those, the ones the command line gave too, combined with the file's (`[safety]`).
    pub combined: Vec<&'static Key>,
    /// The subcommand's own matches (the innermost), for where each value came from.
    pub matches: ArgMatches,
}

/// Parses `args` (the program's name first): clap's errors, `--help` and `--version` exit
/// here as clap has them do; a settings file that cannot be used is an error.
pub fn parse(args: Vec<OsString>) -> anyhow::Result<Parsed> {
    let mut command = Cli::command();
    // Built, so that a subcommand lists the global flags it inherits (`users --users`).
    command.build();
    let first = command
        .clone()
        .try_get_matches_from(&args)
        .unwrap_or_else(|e| e.exit());
    let (leaf, leaf_matches, command_path) = innermost(&command, &first);
    let path = match leaf_matches.get_one::<PathBuf>("config") {
        Some(path) => Some(path.clone()),
        None => Some(PathBuf::from(config::DEFAULT_FILE)).filter(|p| p.is_file()),
    };
    let Some(path) = path else {
        return finish(first, None, Vec::new(), Vec::new());
    };
    let file = config::load(&path)?;
    let mut extra = Vec::new();
    let (mut applied, mut combined) = (Vec::new(), Vec::new());
    for setting in &file.settings {
        let Some(arg) = leaf
            .get_arguments()
            .find(|a| a.get_long() == Some(setting.key.flag))
        else {
            continue;
        };
        let given = leaf_matches.value_source(arg.get_id().as_str()) == Some(ValueSource::CommandLine);
        if !setting.key.applies_to(&command_path) || (given && !setting.key.combines_with_its_flag()) {
            continue;
        }
        extra.extend(
            setting
                .values
                .iter()
                .map(|v| OsString::from(format!("--{}={v}", setting.key.flag))),
        );
        applied.push(setting.key);
        if given {
            combined.push(setting.key);
        }
    }
    if extra.is_empty() {
        return finish(first, Some(file), applied, combined);
    }
    // Before a `--`, after which a flag would be taken as a positional value.
    let mut args = args;
    let at = args.iter().position(|a| a == "--").unwrap_or(args.len());
    args.splice(at..at, extra);
    let matches = command
        .try_get_matches_from(&args)
        .with_context(|| format!("the settings in {} do not fit this command", path.display()))?;
    finish(matches, Some(file), applied, combined)
}

fn finish(
    matches: ArgMatches,
    file: Option<ConfigFile>,
    applied: Vec<&'static Key>,
    combined: Vec<&'static Key>,
) -> anyhow::Result<Parsed> {
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let (_, leaf, _) = innermost(&Cli::command(), &matches);
    Ok(Parsed {
        cli,
        file,
        applied,
        combined,
        matches: leaf.clone(),
    })
}

/// The innermost subcommand named on the command line, its matches, and its path (`sim serve`).
fn innermost<'a>(
    command: &clap::Command,
    matches: &'a ArgMatches,
) -> (clap::Command, &'a ArgMatches, String) {
    let (mut command, mut matches) = (command.clone(), matches);
    let mut path = Vec::new();
    while let Some((name, sub)) = matches.subcommand() {
        let Some(next) = command.find_subcommand(name).cloned() else {
            break;
        };
        path.push(name.to_owned());
        command = next;
        matches = sub;
    }
    (command, matches, path.join(" "))
}

pub fn run(command: &ConfigCommand, parsed: &Parsed) -> anyhow::Result<()> {
    let ConfigCommand::Show(args) = command;
    print!("{}", show(args, parsed)?);
    Ok(())
}

/// The settings in effect as TOML, each line's comment saying where its value came from.
fn show(args: &ShowArgs, parsed: &Parsed) -> anyhow::Result<String> {
    let agent = &args.agent;
    let bounds = agent.sim.safety.bounds()?;
    let strings =
        |items: Vec<String>| toml::Value::Array(items.into_iter().map(toml::Value::String).collect());
    // Absolute, so that the output read back as a file (whose relative paths are taken from
    // its own folder) names the same files.
    let path = |p: &Path| {
        let p = std::path::absolute(p).unwrap_or_else(|_| p.to_owned());
        toml::Value::String(p.display().to_string())
    };
    let point = |p: [f64; 3]| toml::Value::Array(p.into_iter().map(toml::Value::Float).collect());
    let device = agent
        .device
        .to_possible_value()
        .map_or_else(|| format!("{:?}", agent.device), |v| v.get_name().to_owned());
    // In the joints' order (a toml::Table would sort them).
    let steps: Vec<String> = crate::robot::safety::SafetyBounds::STEP_NAMES
        .iter()
        .zip(bounds.max_step.to_array())
        .map(|(name, step)| format!("{name} = {}", toml::Value::Float(step)))
        .collect();
    let steps = format!("{{ {} }}", steps.join(", "));
    let domain_env = std::env::var(crate::ros2::DOMAIN_VARIABLE).ok();
    let urdf_env = std::env::var(crate::robot::urdf::URDF_VARIABLE).ok();
    let value_of = |key: &Key| -> (toml::Value, Option<String>) {
        match key.name {
            "domain_id" => (
                toml::Value::Integer(i64::from(agent.dds.domain_id)),
                domain_env
                    .as_ref()
                    .map(|_| format!("${}", crate::ros2::DOMAIN_VARIABLE)),
            ),
            "interfaces" => (
                strings(agent.dds.interfaces.iter().map(ToString::to_string).collect()),
                None,
            ),
            "namespace" => (toml::Value::String(agent.dds.namespace.clone()), None),
            "remap" => (
                strings(agent.dds.remaps.iter().map(ToString::to_string).collect()),
                None,
            ),
            "urdf" => (
                path(&crate::robot::urdf::urdf_path(agent.sim.urdf.as_deref())),
                urdf_env
                    .as_ref()
                    .map(|_| format!("${}", crate::robot::urdf::URDF_VARIABLE)),
            ),
            "ik_position_tolerance" => (toml::Value::Float(agent.sim.ik.ik_position_tolerance), None),
            "ik_angle_tolerance" => (toml::Value::Float(agent.sim.ik.ik_angle_tolerance), None),
            "workspace_min" => (point(bounds.workspace.min), None),
            "workspace_max" => (point(bounds.workspace.max), None),
            "max_step" => (toml::Value::String(steps.clone()), None),
            "library" => (
                agent
                    .library
                    .as_deref()
                    .map_or_else(|| toml::Value::String(String::new()), path),
                None,
            ),
            "device" => (toml::Value::String(device.clone()), None),
            "http" => (toml::Value::String(agent.http.to_string()), None),
            "users" => (
                path(&crate::link::users::users_path(agent.access.users.as_deref())),
                None,
            ),
            _ => (toml::Value::String(String::new()), None),
        }
    };
    let mut lines = vec![match &parsed.file {
        Some(file) => format!(
            "# The settings in effect; the file read is {}",
            file.path.display()
        ),
        None => format!(
            "# The settings in effect; no settings file (--config FILE, or {} here)",
            config::DEFAULT_FILE
        ),
    }];
    let mut section = "";
    let show = Cli::command()
        .find_subcommand("config")
        .and_then(|c| c.find_subcommand("show"))
        .cloned()
        .unwrap_or_else(|| clap::Command::new("show"));
    for key in KEYS {
        if key.section != section {
            section = key.section;
            lines.push(format!("\n[{section}]"));
        }
        let (value, environment) = value_of(key);
        let from = source(key, parsed, &show, environment);
        let text = match (&value, key.name) {
            (toml::Value::String(s), "library") if s.is_empty() => {
                lines.push(format!(
                    "# library: none (the agent trains a fresh SANER)   # {from}"
                ));
                continue;
            }
            (toml::Value::String(s), "max_step") => format!("{} = {s}", key.name),
            _ => format!("{} = {value}", key.name),
        };
        lines.push(format!("{text:<58} # {from}"));
    }
    Ok(lines.join("\n") + "\n")
}

/// Where `key`'s value came from, in words; `environment` names the variable a default was
/// read from, if one was.
fn source(key: &Key, parsed: &Parsed, show: &clap::Command, environment: Option<String>) -> String {
    // The file's values reach the command as flags, so the file's keys are told first.
    if let Some(file) = &parsed.file
        && parsed.applied.contains(&key)
    {
        return if parsed.combined.contains(&key) {
            format!("{} and --{}, the stricter", file.path.display(), key.flag)
        } else {
            file.path.display().to_string()
        };
    }
    let given = show
        .get_arguments()
        .find(|a| a.get_long() == Some(key.flag))
        .and_then(|a| parsed.matches.value_source(a.get_id().as_str()));
    match given {
        Some(ValueSource::CommandLine) => format!("--{}", key.flag),
        _ => environment.unwrap_or_else(|| "default".to_owned()),
    }
}
