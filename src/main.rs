use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = match hoi::cli::Cli::from_args(std::env::args_os()) {
        Ok(cli) => cli,
        // A `--ros-args` clap never saw: a usage error, as clap's are.
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    match hoi::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // A reader that stops early (`hoi infer … | head`) is not an error.
        Err(e)
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            ExitCode::SUCCESS
        }
        // Ctrl-C during training: a note, not an error, and the shell's 130.
        Err(e)
            if e.downcast_ref::<hoi::train::interrupt::Interrupted>()
                .is_some() =>
        {
            eprintln!("{e}");
            ExitCode::from(130)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
