# PyInstaller recipe for the brdflab desktop bundle (one folder: dist/brdflab/brdflab).
#
#     packaging/build.sh            (or: cd packaging && pyinstaller --noconfirm brdflab.spec)
#
# The app's packages (app, core, devices, resources) are taken from the repository root, so
# the build does not depend on how brdflab is installed in the venv (editable or not).
# -*- mode: python -*-

import os
from pathlib import Path

from PyInstaller.utils.hooks import collect_data_files, collect_submodules, copy_metadata

HERE = Path(SPECPATH).resolve()  # noqa: F821  (SPECPATH is set by PyInstaller)
ROOT = HERE.parent

# --- our own packages: every module, since some are imported by name at run time ----------
#  app.cli.main imports app.cli.cmd_<name>; devices.registry imports the built-in drivers
#  ("module:attr" strings); core.reconstruction.reconstruct registers methods on import.
hiddenimports = []
for pkg in ("app", "core", "devices", "resources"):
    hiddenimports += collect_submodules(pkg)

# --- third-party modules imported lazily or by name -----------------------------------------
hiddenimports += [
    "rawpy",  # core.acquisition.hdr imports it inside read_raw
    "OpenEXR",  # core.acquisition.hdr imports it inside the EXR readers/writers
    "Imath",
    "pidng",
    "pidng.core",
    "h5py",
    "cv2",
    "scipy.sparse.linalg",
    "scipy.ndimage",
    "scipy.optimize",
    "pywt",
    "platformdirs",
    "PySide6.QtSvg",  # the window icon is an SVG (the qsvg/qsvgicon plugins link QtSvg)
    "PySide6.QtTest",  # the --demo drives the widgets with QTest
    # pyqtgraph.Qt.OpenGLHelpers imports these by name on every import of pyqtgraph
    "PySide6.QtOpenGL",
    "PySide6.QtOpenGLWidgets",
]
hiddenimports += collect_submodules("pymodbus")
# serial.serial_for_url("socket://...") imports serial.urlhandler.protocol_<scheme> by name.
hiddenimports += collect_submodules("serial")
hiddenimports += collect_submodules("superqt.utils")

# --- data ------------------------------------------------------------------------------------
datas = [
    (str(ROOT / "resources" / "rigs" / "*.toml"), "resources/rigs"),
    (str(ROOT / "resources" / "icons" / "*.svg"), "resources/icons"),
    (str(HERE / "brdflab.png"), "resources/icons"),
]
# brdflab's own metadata: `brdflab --version` reads it, and its `brdflab.devices` entry points
# (the registry also has the same drivers built in, so the bundle works without them).
datas += copy_metadata("brdflab")
datas += collect_data_files("pidng")

# --- what not to ship ------------------------------------------------------------------------
# Only QtCore, QtGui, QtWidgets, QtSvg (plus QtTest for --demo, QtOpenGL(Widgets) for
# pyqtgraph) are used; the PySide6 wheels
# bring WebEngine, Pdf, 3D, Multimedia, QML/Quick, ... which would add hundreds of MB.
QT_UNUSED = [
    "Qt3DAnimation", "Qt3DCore", "Qt3DExtras", "Qt3DInput", "Qt3DLogic", "Qt3DRender",
    "QtBluetooth", "QtCanvasPainter", "QtCharts", "QtConcurrent", "QtDataVisualization",
    "QtDBus", "QtDesigner", "QtGraphs", "QtGraphsWidgets", "QtHelp", "QtHttpServer",
    "QtLocation", "QtMultimedia", "QtMultimediaWidgets", "QtNetwork", "QtNetworkAuth", "QtNfc",
    "QtPdf", "QtPdfWidgets", "QtPositioning", "QtPrintSupport",
    "QtQml", "QtQuick", "QtQuick3D", "QtQuickControls2", "QtQuickTest", "QtQuickWidgets",
    "QtRemoteObjects", "QtScxml", "QtSensors", "QtSerialBus", "QtSerialPort", "QtSpatialAudio",
    "QtSql", "QtStateMachine", "QtSvgWidgets", "QtTextToSpeech", "QtUiTools", "QtWebChannel",
    "QtWebEngineCore", "QtWebEngineQuick", "QtWebEngineWidgets", "QtWebSockets", "QtWebView",
    "QtXml", "QtAxContainer",
]
excludes = [f"PySide6.{m}" for m in QT_UNUSED] + [
    # other Qt bindings (PyInstaller refuses to bundle two) and pyqtgraph's optional parts
    "PyQt5", "PyQt6", "PySide2",
    "pyqtgraph.opengl", "pyqtgraph.examples", "pyqtgraph.jupyter", "OpenGL",
    # dev tools and heavy optional imports
    "tkinter", "matplotlib", "IPython", "jupyter_rfb", "pytest", "pytestqt", "_pytest",
    "ruff", "importlinter", "PyInstaller",
    # (numpy.f2py stays: scipy's array_api_compat walks the whole numpy namespace)
]

a = Analysis(  # noqa: F821
    [str(HERE / "brdflab_main.py")],
    pathex=[str(ROOT)],
    binaries=[],
    datas=datas,
    hiddenimports=hiddenimports,
    hookspath=[],
    hooksconfig={},
    runtime_hooks=[],
    excludes=excludes,
    noarchive=False,
)


# Drop the Qt shared libraries, plugins, QML and translations of the modules we excluded; the
# PySide6 hooks only collect what analysis finds, but some plugins drag their libraries in.
def _unwanted(dest: str) -> bool:
    d = dest.replace(os.sep, "/")
    bad_parts = (
        "/qml/", "Qt/translations/qtwebengine", "Qt/resources/qtwebengine",
        "libexec/QtWebEngineProcess",
        "plugins/multimedia/", "plugins/sceneparsers/", "plugins/renderers/",
        "plugins/geometryloaders/", "plugins/assetimporters/", "plugins/position/",
        "plugins/sensors/", "plugins/qmltooling/", "plugins/webview/", "plugins/canbus/",
        "plugins/texttospeech/", "plugins/sqldrivers/", "plugins/designer/",
        "plugins/renderplugins/", "plugins/geoservices/",
        "imageformats/libqpdf",
    )
    if any(p in d for p in bad_parts):
        return True
    name = d.rsplit("/", 1)[-1]
    bad_libs = (
        "libQt6WebEngine", "libQt6Pdf", "libQt63D", "libQt6Multimedia", "libQt6Quick",
        "libQt6Qml", "libQt6Designer", "libQt6Charts", "libQt6DataVisualization",
        "libQt6Graphs", "libQt6Location", "libQt6Positioning", "libQt6Sensors", "libQt6Bluetooth",
        "libQt6SpatialAudio", "libQt6TextToSpeech", "libQt6WebView", "libQt6WebChannel",
        "libQt6WebSockets", "libQt6Sql", "libQt6ShaderTools",
        # (not libav*/libsw*: cv2 links its own FFmpeg and will not import without it)
    )
    return name.startswith(bad_libs)


a.binaries = [b for b in a.binaries if not _unwanted(b[0])]
a.datas = [d for d in a.datas if not _unwanted(d[0])]

pyz = PYZ(a.pure)  # noqa: F821

exe = EXE(  # noqa: F821
    pyz,
    a.scripts,
    [],
    exclude_binaries=True,
    name="brdflab",
    debug=False,
    bootloader_ignore_signals=False,
    strip=False,
    upx=False,
    console=True,  # a CLI as well as a GUI: --version, info, scan ... print to the terminal
)

coll = COLLECT(  # noqa: F821
    exe,
    a.binaries,
    a.datas,
    strip=False,
    upx=False,
    name="brdflab",
)
