"""Bundles signed with SSH keys, as git signs commits: ``ssh-keygen -Y sign`` writes a
detached signature beside the bundle (``BUNDLE.sig``), ``ssh-keygen -Y verify`` checks it
against an allowed-signers file (one ``principal key`` line per trusted person, the format of
git's ``gpg.ssh.allowedSignersFile``). A lab that shares bundles then imports only those its
members signed; the signer's principal is recorded with each imported run.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from workbench.errors import WorkbenchInputError, first_line

NAMESPACE = "workbench-bundle"
"""The signature's namespace: a signature made for anything else (a git commit) is refused."""
SIGNATURE_SUFFIX = ".sig"
TIMEOUT_S = 60


def signature_path(bundle: Path) -> Path:
    return bundle.with_name(bundle.name + SIGNATURE_SUFFIX)


def _ssh_keygen(arguments: list[str], stdin: bytes | None = None) -> subprocess.CompletedProcess:
    program = shutil.which("ssh-keygen")
    if program is None:
        raise WorkbenchInputError(
            "signing and checking bundles needs ssh-keygen (OpenSSH 8.2 or later); install "
            "the openssh-client package"
        )
    return subprocess.run(
        [program, *arguments], input=stdin, capture_output=True, timeout=TIMEOUT_S
    )


def sign_bundle(bundle: Path, key: Path) -> Path:
    """Sign ``bundle`` with the SSH private key ``key``; returns the signature's path."""
    if not key.is_file():
        raise WorkbenchInputError(f"--sign {key}: no such key file")
    target = signature_path(bundle)
    target.unlink(missing_ok=True)  # ssh-keygen refuses to overwrite one
    done = _ssh_keygen(["-Y", "sign", "-f", str(key), "-n", NAMESPACE, str(bundle)])
    if done.returncode != 0 or not target.is_file():
        reason = first_line(Exception(done.stderr.decode(errors="replace")), 200)
        raise WorkbenchInputError(f"cannot sign '{bundle}' with {key}: {reason}")
    return target


def trusted_signer(bundle: Path, allowed_signers: Path) -> str:
    """The principal of ``allowed_signers`` whose key signed ``bundle``, or a one-line error:
    no signature beside it, a signature of another file or by a key not listed."""
    if not allowed_signers.is_file():
        raise WorkbenchInputError(f"--trusted {allowed_signers}: no such allowed-signers file")
    signature = signature_path(bundle)
    if not signature.is_file():
        raise WorkbenchInputError(
            f"bundle '{bundle}' has no signature ({signature.name} beside it); only signed "
            "bundles are imported with --trusted"
        )
    found = _ssh_keygen(["-Y", "find-principals", "-s", str(signature), "-f", str(allowed_signers)])
    principals = found.stdout.decode(errors="replace").split()
    if found.returncode != 0 or not principals:
        raise WorkbenchInputError(
            f"bundle '{bundle}' is signed by a key that {allowed_signers} does not list"
        )
    principal = principals[0]
    arguments = ["-Y", "verify", "-f", str(allowed_signers), "-I", principal, "-n", NAMESPACE]
    done = _ssh_keygen([*arguments, "-s", str(signature)], stdin=bundle.read_bytes())
    if done.returncode != 0:
        raise WorkbenchInputError(
            f"bundle '{bundle}': its signature by {principal} does not match its content "
            "(changed after signing?)"
        )
    return principal
