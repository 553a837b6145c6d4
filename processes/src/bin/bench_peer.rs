//! One side of a bare one-way hop for the baselines of `float bench`
//! ([`float_processes::tools::bench::peer`]).

fn main() -> std::process::ExitCode {
    float_processes::tools::bench::peer::main()
}
