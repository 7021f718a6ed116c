"""Every user-facing error of the four packages is an InputError (or, for an output that could not
be written, an OutputError), so the CLI's catch of those two bases holds."""

import importlib
import inspect
import pkgutil

import pytest

from runtime.errors import InputError, OutputError

PACKAGES = ("runtime", "render", "conformation", "speech", "talkinghead")


def _modules():
    for name in PACKAGES:
        package = importlib.import_module(name)
        yield package
        for info in pkgutil.walk_packages(package.__path__, prefix=f"{name}."):
            if not info.name.endswith(".__main__"):  # importing it runs the CLI
                yield importlib.import_module(info.name)


def _public_exceptions():
    found = {}
    for module in _modules():
        for attr, value in vars(module).items():
            if (inspect.isclass(value) and issubclass(value, Exception) and not issubclass(value, Warning)
                    and value.__module__ == module.__name__
                    and not attr.startswith("_")):
                found[f"{module.__name__}.{attr}"] = value
    return found


def test_the_walk_finds_the_known_errors():
    names = set(_public_exceptions())
    assert {"runtime.package.records.PackageFormatError", "runtime.tracks.files.TrackFormatError",
            "talkinghead.errors.UserError"} <= names


@pytest.mark.parametrize("name", sorted(_public_exceptions()))
def test_every_public_error_is_an_input_error(name):
    assert issubclass(_public_exceptions()[name], (InputError, OutputError)), \
        f"{name} subclasses neither runtime.errors.InputError nor OutputError"


def test_the_cli_takes_any_input_error_for_a_user_error_and_nothing_else():
    from talkinghead.errors import is_user_error

    class NewFormatError(InputError):
        """A format error added later, which nobody listed anywhere."""

    assert is_user_error(NewFormatError("thing.xyz: field 'a': expected 1, found 2"))
    assert is_user_error(FileNotFoundError(2, "No such file or directory", "x.cpkg"))
    assert is_user_error(OutputError(28, "No space left on device", "out.mp4"))
    assert is_user_error(OSError(28, "No space left on device"))           # a full disk on stdout
    assert not is_user_error(RuntimeError("a bug"))
    assert not is_user_error(ValueError("a bug in our own arithmetic"))
