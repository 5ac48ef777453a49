# cpgrl learner: StatefulSet (one replica) with a PVC for checkpoints; restarts resume. The
# headless Service cpgrl-learner governs it (serviceName), giving the pod the stable DNS name
# cpgrl-learner-0.cpgrl-learner.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: cpgrl-learner
  labels: {app: cpgrl, role: learner}
spec:
  serviceName: cpgrl-learner
  replicas: 1
  selector:
    matchLabels: {app: cpgrl, role: learner}
  template:
    metadata:
      labels: {app: cpgrl, role: learner}
    spec:
      terminationGracePeriodSeconds: 120
      # uid/gid 10001 is the image's user cpgrl; fsGroup makes the volume writable for it.
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      containers:
        - name: learner
          # The root Dockerfile builds it (docker build -t cpgrl:latest .); no registry has it.
          image: cpgrl:latest
          imagePullPolicy: IfNotPresent
          workingDir: /opt/cpgrl
          command: ["/opt/cpgrl/bin/learner", "serve", "--config", "configs/train/forward_cpu.toml",
                    "--connect", "tcp/cpgrl-router:7447", "--run", "forward-cluster",
                    "--out", "/data/runs/forward-cluster", "--resume", "--quiet"]
          volumeMounts:
            - name: runs
              mountPath: /data
          resources:
            requests: {cpu: "2", memory: 2Gi}
  volumeClaimTemplates:
    - metadata:
        name: runs
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi
---
# The learner is a zenoh client of the router and listens on no port, so the headless
# Service has no ports: it exists for the StatefulSet's pod DNS names.
apiVersion: v1
kind: Service
metadata:
  name: cpgrl-learner
  labels: {app: cpgrl, role: learner}
spec:
  clusterIP: None
  selector: {app: cpgrl, role: learner}
