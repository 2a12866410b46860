# sugarl_ros: `make demo` and `make test` set everything up from a fresh clone.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMPS := $(VENV)/.stamps
STEP := tools/setup_step.sh
MSG_SOURCES := $(wildcard msg_defs/msg/*.msg msg_defs/srv/*.srv) msg_defs/CMakeLists.txt msg_defs/package.xml
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: setup test test-fast demo bench bench-gpu clean
setup: $(STAMPS)/package

$(STAMPS)/system: tools/check_system.sh
	@$(STEP) system tools/check_system.sh $(PYTHON)
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/venv: $(STAMPS)/system
	@$(STEP) venv $(PYTHON) -m venv $(VENV)
	@touch $@

$(STAMPS)/deps: $(STAMPS)/venv requirements.txt requirements-build.txt
	@$(STEP) python-dependencies $(PY) -m pip install -r requirements.txt -r requirements-build.txt
	@touch $@

$(STAMPS)/msgs: $(STAMPS)/deps $(MSG_SOURCES)
	@rm -rf build/msg_defs
	@$(STEP) configure-sugarl_msgs cmake -S msg_defs -B build/msg_defs -DCMAKE_PREFIX_PATH=$(abspath $(VENV)) \
		-DCMAKE_INSTALL_PREFIX=$(abspath $(VENV)) -DPython3_EXECUTABLE=$(abspath $(PY)) -DBUILD_TESTING=OFF
	@$(STEP) build-sugarl_msgs cmake --build build/msg_defs --target install -j2
	@$(STEP) import-sugarl_msgs $(PY) -c "import sugarl_msgs.msg, sugarl_msgs.srv"
	@touch $@

$(STAMPS)/package: $(STAMPS)/msgs setup.py package.xml
	@$(STEP) install-sugarl_ros $(PY) -m pip install --no-deps --no-build-isolation -e .
	@touch $@

# make test runs the suite on TEST_WORKERS pytest-xdist workers, each with its share of torch's threads (test/conftest.py);
# xdist's loadgroup scheduler (no groups are marked) finished it in 18.2 min from a fresh clone, its default in 23.3
TEST_WORKERS ?= 2
test: setup
	$(PY) -m pytest test -n $(TEST_WORKERS) --dist loadgroup --durations=40

test-fast: setup   # everything but the graph and slow tiers (pytest.ini): a few minutes
	$(PY) -m pytest test -m "not graph and not slow" --durations=10

demo: setup
	$(PY) -m sugarl_ros.tools.demo --out runs/demo $(DEMO_ARGS)

bench: setup
	$(PY) bench/sim_step.py
	$(PY) bench/update.py
	$(PY) bench/dqn_update.py
	$(PY) bench/threads.py
	$(PY) bench/inverse_input.py
	$(PY) bench/inverse_learnability.py
	$(PY) bench/loop.py
	$(PY) bench/train.py
	$(PY) bench/ingest.py
	$(PY) bench/learner.py
	$(PY) bench/toys.py
	$(PY) bench/deploy.py

bench-gpu:   # on the GPU machine as it is: its own python3 and CUDA torch, the tree on PYTHONPATH, no set-up
	bash bench/gpu.sh

clean:
	rm -rf build $(VENV) runs/demo
