# shellcheck shell=bash
# Source me (bash):  source scripts/env.sh
#
# Puts the repo's venv (.venv, which is also the ament prefix of the ROS 2 wheels) and
# the built messages (.ros_ws/install, from scripts/setup.sh) on the paths, and keeps
# all DDS traffic on loopback. Nothing here is machine-specific: every path is derived
# from this file's location. uavjam_ros/rosenv.py computes the same for Python callers.

_uj_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")/.." && pwd)"
# UAVJAM_ROS_DISTRO=jazzy: the Jazzy venv and workspace (scripts/setup.sh makes both kinds)
if [[ "${UAVJAM_ROS_DISTRO:-kilted}" == jazzy ]]; then
    _uj_venv="$_uj_root/.venv-jazzy"
    _uj_ws="$_uj_root/.ros_ws-jazzy/install"
else
    _uj_venv="$_uj_root/.venv"
    _uj_ws="$_uj_root/.ros_ws/install"
fi

if [[ ! -x "$_uj_venv/bin/python" ]]; then
    echo "env.sh: $_uj_venv is missing; run: UAVJAM_ROS_DISTRO=${UAVJAM_ROS_DISTRO:-kilted} bash scripts/setup.sh" >&2
fi

_uj_sp=""
for _uj_d in "$_uj_venv"/lib/python3.*/site-packages; do [[ -d "$_uj_d" ]] && _uj_sp="$_uj_d"; done
_uj_ws_sp=""
for _uj_d in "$_uj_ws"/lib/python3.*/site-packages; do [[ -d "$_uj_d" ]] && _uj_ws_sp="$_uj_d"; done

# Shared libraries: the messages we built, the venv prefix, and the wheels' vendored
# libs (ros_*.libs). With these set, ros_wheels_bootstrapper's re-exec of every Python
# start is unnecessary, so we mark it done.
_uj_ld="$_uj_ws/lib:$_uj_venv/lib"
for _uj_d in "$_uj_sp"/ros_*.libs; do [[ -d "$_uj_d" ]] && _uj_ld="$_uj_ld:$_uj_d"; done

export UAVJAM_ROOT="$_uj_root"
export VIRTUAL_ENV="$_uj_venv"
case ":$PATH:" in *":$_uj_venv/bin:"*) ;; *) export PATH="$_uj_venv/bin:$PATH" ;; esac
# Only our prefixes: mixing in a sourced /opt/ros/<distro> would mix two ROS builds.
export AMENT_PREFIX_PATH="$_uj_ws:$_uj_venv"
export CMAKE_PREFIX_PATH="$_uj_ws:$_uj_venv"
if [[ -n "$_uj_ws_sp" ]]; then
    case ":${PYTHONPATH:-}:" in *":$_uj_ws_sp:"*) ;; *) export PYTHONPATH="$_uj_ws_sp${PYTHONPATH:+:$PYTHONPATH}" ;; esac
fi
case ":${LD_LIBRARY_PATH:-}:" in *":$_uj_ws/lib:"*) ;; *) export LD_LIBRARY_PATH="$_uj_ld${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ;; esac
export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1

# ROS 2 middleware, and DDS on loopback only (never anything outside 127.0.0.0/8).
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_STATIC_PEERS=""
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"

unset _uj_root _uj_venv _uj_ws _uj_sp _uj_ws_sp _uj_ld _uj_d
