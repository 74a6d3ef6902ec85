"""The modelDescription.xml of a slave class: what both FMU builders start from
(components/packaging/pythonfmu_build.py for the pythonfmu kind,
components/packaging/native_build.py for the C kind)."""
from __future__ import annotations

from typing import TYPE_CHECKING
from xml.dom.minidom import parseString
from xml.etree.ElementTree import tostring

if TYPE_CHECKING:
    from .base import RdobSlave


def model_description(slave_cls: type[RdobSlave], guid: str, generation_tool: str | None = None) -> bytes:
    """modelDescription.xml bytes of ``slave_cls`` with the given GUID (and generationTool, else pythonfmu's)."""
    slave = slave_cls(instance_name="modelDescription", resources=None)
    root = slave.to_xml()
    root.set("guid", "{%s}" % guid)
    if generation_tool is not None:
        root.set("generationTool", generation_tool)
    return parseString(tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")
