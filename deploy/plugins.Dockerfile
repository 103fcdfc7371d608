# Strategy plugins on top of the subcdm image (deploy/containers.sh build
# --with PATH): the context holds their sources (src/) or wheels (plugins/),
# their dependencies' wheels (plugins/) and what to install (plugins.txt); pip
# installs offline, from them and the project's cached wheels (/wheels, a
# build volume), building a source with the image's own setuptools.
ARG IMAGE
FROM ${IMAGE}
COPY . /tmp
RUN pip install --no-index --no-build-isolation --find-links /tmp/plugins --find-links /wheels \
      $(cat /tmp/plugins.txt) \
 && rm -rf /tmp/plugins /tmp/src /tmp/plugins.txt /tmp/requirements.txt \
 && python -c 'from subcdm.core import strategies; [strategies.resolve(n) for n in strategies.names()]; print("strategies:", ", ".join(strategies.names()))'
