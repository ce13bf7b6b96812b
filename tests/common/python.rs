//! The Python of the system tests: one virtual environment under `target/`
//! with the pinned packages of `tests/python/requirements.txt`, made by the
//! first test that needs it and reused by every later one (a file lock makes
//! test binaries that run at once wait for each other, not build it twice).
//! Nothing is installed by hand: a fresh machine needs only `python3` with its
//! `venv` module (`HMC_TEST_PYTHON` names another interpreter).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The pinned packages.
const REQUIREMENTS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/python/requirements.txt"
);
/// The Python package of the environments (crates/gym).
const GYM_PACKAGE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../gym");

/// The build's target directory (CARGO_TARGET_TMPDIR is `<target>/tmp`).
fn target_dir() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .expect("CARGO_TARGET_TMPDIR has a parent")
        .to_path_buf()
}

/// Runs `command`, panicking with its output and `what` if it fails.
fn run(what: &str, command: &mut Command) {
    let output = command
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot start {:?}: {e}", command.get_program()));
    assert!(
        output.status.success(),
        "{what} failed ({}):\n{}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
}

/// Holds an exclusive lock on `<target>/python-env.lock` while it lives.
fn lock() -> File {
    let path = target_dir().join("python-env.lock");
    let file =
        File::create(&path).unwrap_or_else(|e| panic!("cannot create {}: {e}", path.display()));
    file.lock()
        .unwrap_or_else(|e| panic!("cannot lock {}: {e}", path.display()));
    file
}

/// The virtual environment's interpreter, the environment made (or remade,
/// when the requirements changed) first.
pub fn python() -> &'static Path {
    static PYTHON: OnceLock<PathBuf> = OnceLock::new();
    PYTHON.get_or_init(|| {
        let _lock = lock();
        let dir = target_dir().join("python-env");
        let python = dir.join("bin").join("python");
        let base = std::env::var("HMC_TEST_PYTHON").unwrap_or_else(|_| "python3".into());
        let requirements = std::fs::read_to_string(REQUIREMENTS)
            .unwrap_or_else(|e| panic!("cannot read {REQUIREMENTS}: {e}"));
        // What the environment was made from: another interpreter remakes it too.
        let wanted = format!("# made by {base}\n{requirements}");
        let stamp = dir.join("requirements.installed");
        if std::fs::read_to_string(&stamp).ok().as_deref() == Some(wanted.as_str()) {
            return python;
        }
        let _ = std::fs::remove_dir_all(&dir);
        run(
            &format!(
                "making the tests' virtual environment with `{base} -m venv` (on Debian and \
                 Ubuntu the module is in the package python3-venv)"
            ),
            Command::new(&base).args(["-m", "venv"]).arg(&dir),
        );
        run(
            &format!("installing {REQUIREMENTS} into {}", dir.display()),
            pip_install(&python).args(["-r", REQUIREMENTS]),
        );
        std::fs::write(&stamp, wanted)
            .unwrap_or_else(|e| panic!("cannot write {}: {e}", stamp.display()));
        python
    })
}

/// `python -m pip install`, quiet and never asking.
fn pip_install(python: &Path) -> Command {
    let mut command = Command::new(python);
    command.args([
        "-m",
        "pip",
        "install",
        "--quiet",
        "--disable-pip-version-check",
        "--no-input",
    ]);
    command
}

/// `PATH` with the directory of `python` first.
fn with_bin_first(python: &Path) -> std::ffi::OsString {
    let bin = python
        .parent()
        .expect("the interpreter is in a bin directory");
    let rest = std::env::var_os("PATH").unwrap_or_default();
    std::env::join_paths(std::iter::once(bin.to_path_buf()).chain(std::env::split_paths(&rest)))
        .expect("PATH entries join")
}

/// The interpreter of [`python`] with the `hmc_gym` package of this checkout
/// built (by maturin, in a target directory of its own: the one of this test
/// run is locked by cargo) and installed, once per test binary.
pub fn python_with_gym() -> &'static Path {
    static INSTALLED: OnceLock<()> = OnceLock::new();
    let python = python();
    INSTALLED.get_or_init(|| {
        let _lock = lock();
        run(
            &format!("building and installing {GYM_PACKAGE} (pip, maturin)"),
            pip_install(python)
                .args(["--no-build-isolation", "--no-deps"])
                .args(["--force-reinstall", GYM_PACKAGE])
                .env("CARGO_TARGET_DIR", target_dir().join("gym-build"))
                // The build backend runs the `maturin` of the environment.
                .env("PATH", with_bin_first(python)),
        );
    });
    python
}
