"""Build cfault.fmu (cfault.c: a C FMU that segfaults, exits, hangs or aborts in
fmi2DoStep on purpose) with gcc and the FMI 2.0 headers fmpy ships (fmpy/c-code)."""
from __future__ import annotations

import os
import shutil
import subprocess
import uuid
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

GUID = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "heactv/tests/cfault")) + "}"

MODEL_DESCRIPTION = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="cfault" guid="{GUID}"
    description="fault injection in C: segfault, exit, hang, abort, error in fmi2DoStep"
    generationTool="heactv tests/cfault/build.py" variableNamingConvention="flat"
    numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="cfault" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUstate="true" canSerializeFMUstate="true"
      canNotUseMemoryManagementFunctions="true"/>
  <LogCategories>
    <Category name="logStatusError"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous">
      <Real start="0"/>
    </ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous"
        initial="calculated">
      <Real/>
    </ScalarVariable>
    <ScalarVariable name="fail_time" valueReference="2" causality="parameter" variability="fixed"
        initial="exact" description="start time of the first step that fails [s]">
      <Real start="1e30"/>
    </ScalarVariable>
    <ScalarVariable name="fail_mode" valueReference="3" causality="parameter" variability="fixed"
        initial="exact"
        description="0 never, 1 segfault, 2 _exit(0), 3 hang, 4 abort, 5 log Error and return fmi2Error, 6 fmi2Reset fails">
      <Real start="0"/>
    </ScalarVariable>
    <ScalarVariable name="x0" valueReference="4" causality="parameter" variability="fixed"
        initial="exact">
      <Real start="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def compiler() -> str | None:
    """The C compiler (``$CC`` or gcc/cc on PATH), or None."""
    for cc in (os.environ.get("CC"), "gcc", "cc"):
        if cc and shutil.which(cc):
            return shutil.which(cc)
    return None


def build_cfault_fmu(out_dir: str | Path) -> Path:
    """Compile cfault.c and pack ``out_dir/cfault.fmu``.  RuntimeError without a compiler
    or when the compile fails (its first error line)."""
    import fmpy
    from fmpy import platform as fmpy_platform
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler (gcc or cc, or $CC) on PATH")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    headers = Path(fmpy.__file__).parent / "c-code"
    so = out / "cfault.so"
    proc = subprocess.run([cc, "-shared", "-fPIC", "-O1", "-Wall", "-I", str(headers), str(HERE / "cfault.c"),
                           "-o", str(so)], capture_output=True, text=True)
    if proc.returncode != 0:
        first = next((ln for ln in proc.stderr.splitlines() if "error" in ln), proc.stderr.strip()[:300])
        raise RuntimeError(f"compiling cfault.c failed: {first}")
    fmu = out / "cfault.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", MODEL_DESCRIPTION)
        z.write(so, f"binaries/{fmpy_platform}/cfault.so")
    so.unlink()
    return fmu
