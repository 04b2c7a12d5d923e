//! `saner users`: who may sign in to the supervisor page when the agent is reachable from
//! other machines, and with which role.

use crate::link::users::{self, Users};
use anyhow::{Context, bail};
use clap::{Args, Subcommand, ValueEnum};
use saner_shared::wire::access::Role;
use std::io::BufRead;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct UsersArgs {
    /// The users file. Default: $SANER_CONFIG_DIR/users.json, else
    /// $XDG_CONFIG_HOME/saner/users.json, else ~/.config/saner/users.json. `saner serve
    /// --users` must name the same file.
    #[arg(long, value_name = "FILE", global = true)]
    pub users: Option<PathBuf>,

    #[command(subcommand)]
    pub command: UsersCommand,
}

#[derive(Debug, Subcommand)]
pub enum UsersCommand {
    /// Add a user. Without --password-stdin a random password is generated and printed once;
    /// only its argon2 hash is kept.
    Add {
        name: String,
        #[arg(long, value_enum)]
        role: RoleArg,
        /// Read the password from the first line of stdin (at least 12 characters).
        #[arg(long)]
        password_stdin: bool,
        /// Give an existing user a new password and role (their sessions end).
        #[arg(long)]
        replace: bool,
    },
    /// List the users and their roles.
    List,
    /// Remove a user: their sessions and open pages end within seconds, even on an agent
    /// already running.
    Remove { name: String },
}

/// A role, as the command line names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RoleArg {
    /// Watches the robot's streams; sends nothing.
    Viewer,
    /// Also browses recordings and labels them.
    Labeler,
    /// Also commands the robot: stop, pause, resume.
    Operator,
}

impl From<RoleArg> for Role {
    fn from(r: RoleArg) -> Self {
        match r {
            RoleArg::Viewer => Role::Viewer,
            RoleArg::Labeler => Role::Labeler,
            RoleArg::Operator => Role::Operator,
        }
    }
}

pub fn run(args: &UsersArgs) -> anyhow::Result<()> {
    let path = users::users_path(args.users.as_deref());
    match &args.command {
        UsersCommand::Add {
            name,
            role,
            password_stdin,
            replace,
        } => {
            users::check_name(name)?;
            let (password, generated) = if *password_stdin {
                let mut line = String::new();
                std::io::stdin()
                    .lock()
                    .read_line(&mut line)
                    .context("reading the password from stdin")?;
                let password = line.trim_end_matches(['\r', '\n']).to_owned();
                if password.is_empty() {
                    bail!("no password on stdin");
                }
                (password, false)
            } else {
                (users::generate_password()?, true)
            };
            Users::edit(&path, |list| list.add(name, (*role).into(), &password, *replace))?;
            tracing::info!(user = name.as_str(), role = %Role::from(*role), path = %path.display(), "user saved");
            println!("{name} ({}) saved in {}", Role::from(*role), path.display());
            if generated {
                // On stdout, not in the log: it is shown this once and never stored.
                println!("password (shown once): {password}");
            }
        }
        UsersCommand::List => {
            let list = Users::load(&path)?;
            if list.users.is_empty() {
                println!("no users in {}", path.display());
            }
            for u in &list.users {
                println!("{:<24} {}", u.name, u.role);
            }
        }
        UsersCommand::Remove { name } => {
            Users::edit(&path, |list| list.remove(name))?;
            println!("{name} removed from {}", path.display());
        }
    }
    Ok(())
}
