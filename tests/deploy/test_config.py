"""DDS and bridge configuration: the CycloneDDS XML each setting produces, and bad settings refused."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from ddc.deploy.bridge import BridgeCfg
from ddc.deploy.dds.transport import DdsCfg, cyclone_xml


def test_loopback_config_is_multicast_free_on_lo() -> None:
    root = ET.fromstring(cyclone_xml(DdsCfg.loopback(42)))
    dom = root.find("Domain")
    assert dom is not None
    assert dom.find("General/Interfaces/NetworkInterface").get("name") == "lo"  # type: ignore[union-attr]
    assert dom.findtext("General/AllowMulticast") == "false"
    assert [p.get("address") for p in dom.findall("Discovery/Peers/Peer")] == ["127.0.0.1"]
    assert dom.findtext("Discovery/ParticipantIndex") == "auto"


def test_robot_config_names_the_interface_like_unitrees_sdk() -> None:
    root = ET.fromstring(cyclone_xml(DdsCfg(domain_id=0, interface="enp3s0")))
    assert root.find("Domain/General/Interfaces/NetworkInterface").get("name") == "enp3s0"  # type: ignore[union-attr]
    assert root.findtext("Domain/General/AllowMulticast") == "default"
    assert root.find("Domain/Discovery/Peers") is None
    # an interface name cannot inject XML
    assert ET.fromstring(cyclone_xml(DdsCfg(interface='a"b<c'))) is not None


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="domain id"):
        DdsCfg(domain_id=300)
    with pytest.raises(ValueError, match="unicast peers"):
        DdsCfg(multicast=False)
    with pytest.raises(ValueError, match="uint8_as"):
        DdsCfg(uint8_as="int8")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="--mode-machine"):
        BridgeCfg(accept_unchecked_state=True)
    with pytest.raises(ValueError):
        BridgeCfg(state_timeout=0.0)
    cfg = BridgeCfg(domain=0, interface="enp3s0", peers=("192.168.123.161",)).dds()
    assert cfg.peers == ("192.168.123.161",) and not cfg.multicast and cfg.domain_id == 0
