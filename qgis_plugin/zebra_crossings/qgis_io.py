"""Moving data between QGIS and zebra_gis: extents, layers <-> GeoDataFrames, result loading.

zebra_gis works on files and GeoDataFrames; QGIS on layers. A QGIS feature source is handed to
the library by writing it to a temporary GeoPackage with QGIS's own writer and reading that back
with geopandas: it works for every provider (memory layers, selections, PostGIS...), keeps the
CRS, and needs no field-by-field conversion.
"""

import contextlib
import os
import re
import uuid
from urllib.parse import parse_qs

from qgis.core import (
    QgsCoordinateReferenceSystem,
    QgsCoordinateTransform,
    QgsFeatureRequest,
    QgsProcessingContext,
    QgsProcessingException,
    QgsProcessingUtils,
    QgsVectorFileWriter,
    QgsVectorLayer,
    QgsWkbTypes,
)

WGS84 = "EPSG:4326"


def extent_bbox_wgs84(alg, parameters, name, context):
    """An optional extent parameter as ``(W, S, E, N)`` in degrees (EPSG:4326), or ``None``."""
    if parameters.get(name) in (None, ""):
        return None
    rect = alg.parameterAsExtent(parameters, name, context)
    if rect is None or rect.isNull() or rect.isEmpty():
        return None
    crs = alg.parameterAsExtentCrs(parameters, name, context)
    wgs84 = QgsCoordinateReferenceSystem(WGS84)
    big = max(abs(rect.xMinimum()), abs(rect.xMaximum())) > 180 or max(abs(rect.yMinimum()), abs(rect.yMaximum())) > 90
    if big and (not crs.isValid() or crs.isGeographic()):
        # metres read as degrees: no CRS came with the extent (no project, or a geographic one)
        raise QgsProcessingException(
            f"the area of interest {rect.xMinimum():g},{rect.xMaximum():g},{rect.yMinimum():g},{rect.yMaximum():g} "
            "looks like projected coordinates (metres), but no CRS came with it, so it was read as degrees: "
            "add the CRS, e.g. 452900,453300,5412200,5412600 [EPSG:32631], or draw it on the map"
        )
    if crs.isValid() and crs != wgs84:
        transform = QgsCoordinateTransform(crs, wgs84, context.transformContext())
        rect = transform.transformBoundingBox(rect)
    w, s, e, n = rect.xMinimum(), rect.yMinimum(), rect.xMaximum(), rect.yMaximum()
    if e - w > 5.0 and n - s > 5.0:
        # "2.36,48.86,2.37,48.87" typed as W,S,E,N reads as xmin,xmax,ymin,ymax: a 46-degree box
        raise QgsProcessingException(
            f"the area of interest spans {e - w:.1f} x {n - s:.1f} degrees; an extent typed as text is "
            "xmin,xmax,ymin,ymax (W,E,S,N) in QGIS, not W,S,E,N: e.g. 2.36,2.37,48.86,48.87 [EPSG:4326], "
            "or draw it on the map"
        )
    return (w, s, e, n)


_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")


def optional_number(alg, parameters, name, context):
    """The value of an optional number parameter, ``None`` when it was left unset."""
    value = parameters.get(name)
    if value in (None, ""):
        return None
    if isinstance(value, str) and not _NUMBER.fullmatch(value.strip()):
        # QGIS lets any text through for an optional number, and parameterAsDouble reads
        # "0,7" (a German/French decimal comma), "1_0" or "abc" as 0.0: refuse it instead
        raise QgsProcessingException(
            f"{name}: {value!r} is not a number; write it with a decimal point (e.g. 0.7) "
            "or leave it empty")
    return alg.parameterAsDouble(parameters, name, context)


def imagery_from_layer(layer, feedback=None):
    """What zebra_gis accepts as imagery for a raster layer: a file path or an XYZ URL template.

    GDAL layers give their file (GeoTIFF, VRT, a ``GPKG:file:table`` connection...); one whose
    file has no CRS but which was given one in QGIS gives a VRT carrying it (:func:`_with_layer_crs`).
    QGIS XYZ tile layers (``type=xyz&url=...``) give their URL template with ``{x}``, ``{y}``, ``{z}``.
    """
    if layer is None:
        return None
    source = layer.source()
    if layer.providerType() == "gdal":
        return _with_layer_crs(absolute_file_path(source.split("|", 1)[0]), layer, feedback)
    if layer.providerType() == "wms" and "type=xyz" in source:
        query = parse_qs(source, keep_blank_values=True)
        urls = query.get("url")
        if urls:
            return urls[0]
    raise QgsProcessingException(
        f"Imagery layer '{layer.name()}' ({layer.providerType()}) is neither a raster file nor an "
        "XYZ tile layer; use a GeoTIFF or an XYZ layer (or give the XYZ URL template instead)."
    )


#: A GDAL connection string or virtual file name: ``GPKG:file.gpkg:table``, ``NETCDF:"f.nc":var``,
#: ``/vsicurl/https://...`` (a Windows drive letter, ``C:\\``, is a path)
_NOT_A_PLAIN_PATH = re.compile(r"^(?:[A-Za-z][A-Za-z0-9_]+:|/vsi)|://", re.I)


def absolute_file_path(path):
    """``path`` made absolute when it is a plain, relative path of an existing file or folder;
    anything else as it is: a connection string (``GPKG:ortho.gpkg:table``), a ``/vsi`` path, a URL
    or an XYZ template, or a path that does not exist (the library's message then names it as typed).

    A layer opened from a relative path (``qgis_process run ... IMAGERY=hel.tif``) keeps it in
    its source, and the library recorded it so in each crossing's ``source_image``: a name that
    means nothing from another folder.
    """
    if not isinstance(path, str) or not path or os.path.isabs(path) or _NOT_A_PLAIN_PATH.search(path):
        return path
    return os.path.abspath(path) if os.path.exists(path) else path


def _with_layer_crs(path, layer, feedback=None):
    """``path``, or a VRT of it with the layer's CRS when the file has none but the layer was given
    one in QGIS (Layer Properties > Source): the library would refuse the file ("has a position but
    no CRS") although QGIS shows it in place."""
    crs = layer.crs()
    if not crs.isValid():
        return path
    try:
        from osgeo import gdal
    except ImportError:  # (QGIS ships GDAL's Python bindings; without them the file is used as it is)
        return path
    try:
        ds = gdal.Open(path)
    except RuntimeError:  # (GDAL exceptions switched on): the library names the problem
        return path
    gt = None if ds is None else ds.GetGeoTransform(can_return_null=True)
    if ds is None or ds.GetSpatialRef() is not None or gt is None:
        return path  # a CRS of its own (used), or no georeference at all (the library says so)
    corners = [(gt[0] + gt[1] * c + gt[2] * r, gt[3] + gt[4] * c + gt[5] * r)
               for c in (0, ds.RasterXSize) for r in (0, ds.RasterYSize)]
    if crs.isGeographic() and any(abs(x) > 180 or abs(y) > 90 for x, y in corners):
        return path  # metres under a geographic CRS (QGIS's default for a layer without one): refused as it is
    stem = os.path.splitext(os.path.basename(path))[0]
    out = os.path.join(QgsProcessingUtils.tempFolder(), f"{stem}_crs_{uuid.uuid4().hex[:8]}.vrt")
    gdal.Translate(out, ds, format="VRT", outputSRS=crs.toWkt())
    if feedback is not None:
        feedback.pushInfo(f"{os.path.basename(path)} has no CRS of its own; using the layer's {crs.authid()} "
                          "(set in QGIS)")
    return out


def xyz_layer_options(layer):
    """The tile-source options a QGIS XYZ layer carries (``zmax`` → ``max_zoom``, a tile pixel
    ratio of 2 → ``tile_size=512``, its ``referer`` → a header, its metadata's rights →
    ``attribution``); ``{}`` for any other layer."""
    if layer is None or layer.providerType() != "wms" or "type=xyz" not in layer.source():
        return {}
    query = parse_qs(layer.source(), keep_blank_values=True)
    opts = {}
    try:
        opts["max_zoom"] = int(query["zmax"][0])
    except (KeyError, ValueError, IndexError):
        pass
    if query.get("tilePixelRatio", ["1"])[0].strip() in ("2", "2.0"):
        opts["tile_size"] = 512
    referer = (query.get("referer") or query.get("http-header:referer") or [""])[0]
    if referer:
        opts["headers"] = {"Referer": referer}
    rights = [r for r in layer.metadata().rights() if r.strip()] if hasattr(layer, "metadata") else []
    if rights:
        opts["attribution"] = "; ".join(rights)
    return opts


@contextlib.contextmanager
def imagery_source(imagery, **options):
    """What to hand the library: an opened XYZ tile source for a URL template (with ``options``,
    see :func:`xyz_layer_options`), else the path.

    The XYZ source (zebra_gis.imagery.xyz) is closed when the block ends.
    """
    try:
        from zebra_gis.imagery.xyz import is_xyz_template, open_xyz
    except ImportError:  # an older zebra_gis without XYZ support
        is_xyz_template = open_xyz = None
    if is_xyz_template is not None and is_xyz_template(imagery):
        with open_xyz(imagery, **options) as source:
            yield source
    else:
        if "{z}" in str(imagery) and is_xyz_template is None:
            raise QgsProcessingException(
                "This zebra_gis has no XYZ tile support; upgrade it (python -m pip install --upgrade "
                "zebra_gis) or export the imagery to a GeoTIFF."
            )
        yield imagery


def temp_path(suffix=".gpkg"):
    """A new file name in QGIS's processing temporary folder."""
    return os.path.join(QgsProcessingUtils.tempFolder(), f"zebra_{uuid.uuid4().hex}{suffix}")


def source_to_gdf(source, context, feedback=None, *, name="input", param=None):
    """Read a ``QgsProcessingFeatureSource`` (selection honoured) into a GeoDataFrame.

    The temporary GeoPackage layer has the source's geometry type, or any geometry type when the
    features have several (a GeoPackage layer of crossing nodes and crossing ways, which QGIS
    reports as points): GDAL warned "A geometry of type LINESTRING is inserted into layer ... of
    geometry type POINT" for the first line written into a point layer.

    A layer without a CRS, or whose coordinates are metres under a geographic CRS (QGIS's
    EPSG:4326 for a file without one), is refused with a one-line message (:func:`check_source_crs`).
    """
    import geopandas as gpd

    if source is None:
        raise QgsProcessingException(f"Could not read the {name} layer.")
    check_source_crs(source, name, param)
    path = temp_path()
    options = QgsVectorFileWriter.SaveVectorOptions()
    options.driverName = "GPKG"
    options.layerName = name
    options.fileEncoding = "UTF-8"
    # A source field called "fid" would clash with the GeoPackage FID column.
    if "fid" in [f.name().lower() for f in source.fields()]:
        options.layerOptions = ["FID=zebra_fid"]
    features = []
    for feature in source.getFeatures(QgsFeatureRequest()):
        if feedback is not None and feedback.isCanceled():
            break
        features.append(feature)
    writer = QgsVectorFileWriter.create(
        path,
        source.fields(),
        _copy_wkb_type(source.wkbType(), features),
        source.sourceCrs(),
        context.transformContext(),
        options,
    )
    if writer.hasError() != QgsVectorFileWriter.NoError:
        raise QgsProcessingException(f"Could not copy the {name} layer: {writer.errorMessage()}")
    ids = []
    for feature in features:
        writer.addFeature(feature)
        ids.append(feature.id())
    del writer  # flushes and closes the file
    try:
        gdf = gpd.read_file(path, layer=name)
    finally:
        _remove_gpkg(path)
    if len(gdf) == len(ids):
        # the QGIS feature ids as the index: the library's messages ("crossings 13, 21 lie where the
        # imagery has no pixel") then name the features the user sees, not their rank in the copy
        # (an unnamed index is not written to the output)
        gdf.index = ids
    if "zebra_fid" in gdf.columns:
        gdf = gdf.drop(columns=["zebra_fid"])
    if gdf.crs is None and source.sourceCrs().isValid():
        gdf = gdf.set_crs(source.sourceCrs().toWkt())
    return gdf


def _copy_wkb_type(wkb_type, features):
    """The geometry type of the copy of ``features`` from a source of type ``wkb_type``: that type,
    or ``Unknown`` (any geometry) when some features are of another kind (point, line, polygon) than
    it (a GeoPackage layer holding points and lines, whose type QGIS takes from its first feature).
    A polygon in a multi-polygon layer is no other kind: the copy keeps the source's type."""
    kinds = {QgsWkbTypes.geometryType(f.geometry().wkbType()) for f in features
             if f.hasGeometry() and not f.geometry().isNull()}
    if kinds - {QgsWkbTypes.geometryType(wkb_type)}:
        return QgsWkbTypes.Unknown
    return wkb_type


def check_source_crs(source, name, param=None):
    """A one-line error when the feature ``source`` has no CRS, or a geographic CRS although its
    coordinates are not degrees (a layer in metres whose file has no CRS, given EPSG:4326): the
    library would read metres as degrees and fail far from the cause."""
    what = f"The {name} layer" + (f" ({param})" if param else "")
    fix = ("assign the CRS its coordinates are in (Layer Properties > Source > Assigned Coordinate Reference "
           "System, or Processing's 'Assign projection'), e.g. the local UTM zone, and run again")
    crs = source.sourceCrs()
    if not crs.isValid():
        raise QgsProcessingException(f"{what} has no CRS; {fix}.")
    ext = source.sourceExtent()
    if crs.isGeographic() and not ext.isNull() and not ext.isEmpty() and (
            max(abs(ext.xMinimum()), abs(ext.xMaximum())) > 180.0 + 1e-6
            or max(abs(ext.yMinimum()), abs(ext.yMaximum())) > 90.0 + 1e-6):
        raise QgsProcessingException(
            f"{what} is in {crs.authid() or crs.description()} (degrees) but its coordinates "
            f"({ext.xMinimum():.0f}, {ext.yMinimum():.0f} to {ext.xMaximum():.0f}, {ext.yMaximum():.0f}) are not degrees "
            f"(metres?); {fix}.")


def _remove_gpkg(path):
    for suffix in ("", "-wal", "-shm", "-journal"):
        try:
            os.remove(path + suffix)
        except OSError:
            pass


def _layer_name_option(options, default=None):
    for option in options.split("|"):
        key, _, value = option.partition("=")
        if key.strip().lower() == "layername" and value:
            return value
    return default


def split_layer_uri(uri, default_layer):
    """``(path, layer_name)`` of an output like ``out.gpkg`` or ``out.gpkg|layername=x``."""
    path, _, options = uri.partition("|")
    _require_gpkg(path)
    return path, _layer_name_option(options, default_layer)


def _require_gpkg(path):
    if path.lower().startswith("ogr:"):
        raise QgsProcessingException(
            "Write the output to a GeoPackage file (.gpkg), not a database URI."
        )
    if not path.lower().endswith(".gpkg"):
        raise QgsProcessingException(f"Output '{path}' must be a GeoPackage file (.gpkg).")


def check_gpkg_output(path, inputs=()):
    """Before any work: ``path`` is a GeoPackage name that can be written and is none of the
    input files ``inputs`` (``(what, path)`` pairs; empty paths and URLs are skipped), else a
    one-line error (the library's :func:`zebra_gis.export.atomic.check_output_path`)."""
    from zebra_gis.export.atomic import check_output_path

    if path.lower().startswith("ogr:"):
        _require_gpkg(path)
    check_output_path(path, overwrite=True, option="Output", regular_file=True,
                      inputs=[(what, p) for what, p in inputs if p and "://" not in str(p)])
    _require_gpkg(path)


def input_layer_file(alg, parameters, name, context):
    """``(path, layer name)`` of a vector input stored in a GeoPackage or other OGR file, or
    ``None`` (a memory layer, a database...). The layer name is ``None`` for a one-layer file."""
    if parameters.get(name) in (None, ""):
        return None
    layer = alg.parameterAsVectorLayer(parameters, name, context)
    if layer is None or layer.providerType() != "ogr":
        return None
    path, _, options = layer.source().partition("|")
    return path, _layer_name_option(options)


def refuse_replacing_an_input(path, layer, inputs):
    """A one-line error when output layer ``layer`` of ``path`` is one of the input layers
    ``inputs`` (``(what, (path, layer name))`` pairs from :func:`input_layer_file`)."""
    from zebra_gis.export.atomic import same_file

    for what, src in inputs:
        if src is None or not os.path.exists(path) or not same_file(path, src[0]):
            continue
        name = src[1]
        if name is None:  # a one-layer file: its only layer
            import pyogrio

            names = [str(n) for n in pyogrio.list_layers(src[0])[:, 0]]
            name = names[0] if len(names) == 1 else None
        if name is not None and name.lower() == layer.lower():
            raise QgsProcessingException(
                f"The output layer '{layer}' of {os.path.basename(path)} is the {what} layer; give the "
                "output another layer name (…|layername=…) or another file."
            )


def crossing_layer_output(alg, parameters, context, files=(), layers=()):
    """``(output, path, layer name)`` of the ``OUTPUT`` GeoPackage layer of *verify* and
    *orientation*, checked before any work: a GeoPackage that can be written and is none of the
    input ``files`` (``(what, path)``), and a layer that is none of the input ``layers``
    (``(what, parameter name)``)."""
    output = alg.parameterAsOutputLayer(parameters, "OUTPUT", context)
    path, layer = split_layer_uri(output, "crossings")
    check_gpkg_output(path, files)
    refuse_replacing_an_input(path, layer, [
        (what, input_layer_file(alg, parameters, name, context)) for what, name in layers])
    return output, path, layer


def write_crossing_layer(context, output, path, layer, crossings, run_info, description=""):
    """Add ``crossings`` as ``layer`` to the GeoPackage ``path`` (its other layers kept), with the
    crossings style and ``description`` (what it holds, whose data), to be loaded when the run
    ends; returns its URI."""
    from zebra_gis.export.gpkg import default_style, write_geopackage

    write_geopackage(path, {layer: crossings}, run_info=run_info, update=True,
                     styles={layer: default_style("crossings")},
                     descriptions={layer: description} if description else None)
    replace_load_on_completion(context, output, path, layer)
    return layer_uri(path, layer)


def layer_uri(path, layer):
    return f"{path}|layername={layer}"


def _styled_layer(path, name):
    """The GeoPackage layer opened with its stored default style (``layer_styles``)."""
    layer = QgsVectorLayer(layer_uri(path, name), name, "ogr")  # loadDefaultStyle=True
    return layer if layer.isValid() else None


def load_on_completion(context, path, layer_names, output_name):
    """Ask QGIS to load the GeoPackage's layers, with their stored styles, when the run ends.

    Each layer is opened here (which applies the default style stored in the GeoPackage) and put
    in the context's temporary layer store; QGIS moves it into the project after the run. (A
    URI alone would be opened without its stored style; a layer post-processor is deleted by
    the context while Python still holds it, which crashes QGIS on exit.) Headless runs without
    a project (``qgis_process``) load nothing. Returns the layer URIs.
    """
    uris = [layer_uri(path, name) for name in layer_names]
    project = context.project()
    if project is None:
        return uris
    for name in layer_names:
        layer = _styled_layer(path, name)
        if layer is None:
            continue
        context.temporaryLayerStore().addMapLayer(layer)
        details = QgsProcessingContext.LayerDetails(name, project, output_name)
        details.forceName = True
        context.addLayerToLoadOnCompletion(layer.id(), details)
    return uris


def replace_load_on_completion(context, old, path, name):
    """Load layer ``name`` of ``path`` (styled) instead of the pending result ``old``.

    ``old`` is what a vector destination parameter registered (the bare file name, which QGIS
    would open without the layer name and without the stored style).
    """
    layers = context.layersToLoadOnCompletion()
    if old not in layers:
        return
    details = layers.pop(old)
    layer = _styled_layer(path, name)
    if layer is not None:
        context.temporaryLayerStore().addMapLayer(layer)
        layers[layer.id()] = details
    context.setLayersToLoadOnCompletion(layers)
