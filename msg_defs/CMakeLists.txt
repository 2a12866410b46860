cmake_minimum_required(VERSION 3.16)
project(sugarl_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/MotorCommand.msg"
  "msg/StepInfo.msg"
  "msg/PvmObservation.msg"
  "srv/Reset.srv"
  DEPENDENCIES builtin_interfaces std_msgs sensor_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# The PyPI ros-jazzy wheels were built in a manylinux container, and their
# exported *__rosidl_generator_py targets name that container's Python and NumPy
# headers (/opt/python/cp311-cp311/...), which do not exist here. Point each such
# missing directory at the headers of the Python we build for; any other
# missing include directory is an error.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
get_property(imported_targets DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(target IN LISTS imported_targets)
  get_target_property(include_dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT include_dirs)
    continue()
  endif()
  set(fixed_dirs "")
  foreach(dir IN LISTS include_dirs)
    if(EXISTS "${dir}" OR dir MATCHES "^\\$<")
      list(APPEND fixed_dirs "${dir}")
    elseif(dir MATCHES "numpy")
      list(APPEND fixed_dirs ${Python3_NumPy_INCLUDE_DIRS})
    elseif(dir MATCHES "/include/python3\\.[0-9]+$")
      list(APPEND fixed_dirs ${Python3_INCLUDE_DIRS})
    else()
      message(FATAL_ERROR "${target} names a missing include directory ${dir}; reinstall the ros-jazzy wheels")
    endif()
  endforeach()
  if(NOT fixed_dirs STREQUAL include_dirs)
    list(REMOVE_DUPLICATES fixed_dirs)
    message(STATUS "${target}: container include paths replaced by ${fixed_dirs}")
    set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${fixed_dirs}")
  endif()
endforeach()
